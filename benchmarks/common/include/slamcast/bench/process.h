#pragma once
// Services under test as child processes, so that their CPU time is theirs alone, and the load
// of the machine the figures were taken on.

#include <sys/types.h>

#include <cstdio>
#include <string>
#include <vector>

namespace slamcast::bench {

// Starts argv[0] (a path) with argv and reads its stdout until it prints "listening on
// HOST:PORT", as the slamcast servers do once they serve. Error(kUnavailable) when it cannot be
// started or exits first. The destructor sends SIGTERM and waits for the process to end.
class ListeningProcess {
 public:
  explicit ListeningProcess(const std::vector<std::string>& argv);
  ~ListeningProcess();
  ListeningProcess(const ListeningProcess&) = delete;
  ListeningProcess& operator=(const ListeningProcess&) = delete;

  // HOST:PORT as the process printed it.
  const std::string& address() const { return address_; }
  int port() const;
  // User + system CPU seconds of the process so far (from /proc).
  double cpu_seconds() const;

 private:
  void stop();

  pid_t pid_ = -1;
  FILE* stdout_ = nullptr;
  std::string address_;
};

// The 1-minute load average of the machine.
double load_average();

}  // namespace slamcast::bench
