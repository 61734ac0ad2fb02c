#pragma once
// A fixed pool of worker threads for the CPU backends. parallel_for splits an
// index range into chunks that the workers and the calling thread take from a
// shared counter, so a call returns once every chunk is done, and nested or
// concurrent calls from several threads are safe.

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <future>
#include <mutex>
#include <thread>
#include <vector>

namespace slamcast {

class ThreadPool {
 public:
  // threads == 0 means std::thread::hardware_concurrency().
  explicit ThreadPool(size_t threads = 0);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  // Number of threads that run work, the calling thread included.
  size_t concurrency() const { return workers_.size() + 1; }

  // Calls fn(begin_chunk, end_chunk) over [begin, end) in chunks of at least
  // `grain` indices. Exceptions thrown by fn are rethrown here (the first one).
  void parallel_for(size_t begin, size_t end, size_t grain, const std::function<void(size_t, size_t)>& fn);

  // Runs fn on a worker thread.
  std::future<void> submit(std::function<void()> fn);

  // A process-wide pool sized to the machine.
  static ThreadPool& shared();

 private:
  void worker_loop();

  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> queue_;
  bool stopping_ = false;
};

}  // namespace slamcast
