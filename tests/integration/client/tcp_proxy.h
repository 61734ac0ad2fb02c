#pragma once
// A TCP relay on 127.0.0.1 for tests that cut connections: every accepted connection is relayed
// to `target_port`; cut() closes all of them at once (both directions, as a broken network
// does), while new connections keep being accepted unless set_refusing(true). A handshake delay
// holds each new connection's bytes for a while, as a long or congested link does.

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

namespace slamcast::test {

class TcpProxy {
 public:
  explicit TcpProxy(int target_port);
  ~TcpProxy();
  TcpProxy(const TcpProxy&) = delete;
  TcpProxy& operator=(const TcpProxy&) = delete;

  int port() const { return port_; }
  // Closes every relayed connection now; returns how many there were.
  size_t cut();
  // While refusing, new connections are closed right after accept.
  void set_refusing(bool refusing) { refusing_ = refusing; }
  // New connections relay nothing, either way, until `delay` after they were accepted.
  void set_handshake_delay(std::chrono::milliseconds delay) { handshake_delay_ms_ = delay.count(); }
  size_t connections_accepted() const { return accepted_; }

 private:
  struct Pipe {
    int client = -1;
    int server = -1;
    std::thread thread;
    std::atomic<bool> closed{false};
  };
  void accept_loop();
  static void relay(Pipe* pipe, std::chrono::milliseconds delay);

  int target_port_;
  int listen_fd_ = -1;
  int port_ = 0;
  int wake_[2] = {-1, -1};
  std::atomic<bool> stopping_{false};
  std::atomic<bool> refusing_{false};
  std::atomic<long long> handshake_delay_ms_{0};
  std::atomic<size_t> accepted_{0};
  std::mutex mutex_;
  std::vector<std::unique_ptr<Pipe>> pipes_;
  std::thread acceptor_;
};

}  // namespace slamcast::test
