#include "slamcast/bench/process.h"

#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <iterator>
#include <sstream>

#include "slamcast/core/error.h"

extern char** environ;

namespace slamcast::bench {

ListeningProcess::ListeningProcess(const std::vector<std::string>& argv) {
  if (argv.empty()) throw Error(ErrorCode::kInvalidArgument, "no program to start");
  int fds[2];
  if (pipe(fds) != 0) throw Error(ErrorCode::kUnavailable, std::string("pipe: ") + std::strerror(errno));
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_addclose(&actions, fds[0]);
  posix_spawn_file_actions_addclose(&actions, fds[1]);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const int rc = posix_spawn(&pid_, args[0], &actions, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  close(fds[1]);
  if (rc != 0) {
    close(fds[0]);
    throw Error(ErrorCode::kUnavailable, "cannot start " + argv[0] + ": " + std::strerror(rc));
  }
  stdout_ = fdopen(fds[0], "r");
  char line[512];
  while (std::fgets(line, sizeof line, stdout_) != nullptr) {
    const std::string text(line);
    if (text.rfind("listening on ", 0) == 0) {
      address_ = text.substr(13, text.find_last_not_of("\r\n") - 12);
      return;
    }
  }
  stop();
  throw Error(ErrorCode::kUnavailable, argv[0] + " exited before it was listening");
}

ListeningProcess::~ListeningProcess() { stop(); }

void ListeningProcess::stop() {
  if (pid_ > 0) {
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  if (stdout_ != nullptr) fclose(stdout_);
  stdout_ = nullptr;
}

int ListeningProcess::port() const { return std::stoi(address_.substr(address_.rfind(':') + 1)); }

double ListeningProcess::cpu_seconds() const {
  std::ifstream in("/proc/" + std::to_string(pid_) + "/stat");
  const std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  // The fields after the command name in parentheses start with field 3; utime and stime are
  // fields 14 and 15, in clock ticks.
  std::istringstream fields(all.substr(all.rfind(')') + 2));
  std::string skip;
  for (int field = 3; field < 14; ++field) fields >> skip;
  double utime = 0, stime = 0;
  fields >> utime >> stime;
  return (utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

double load_average() {
  double one_minute = 0;
  std::ifstream("/proc/loadavg") >> one_minute;
  return one_minute;
}

}  // namespace slamcast::bench
