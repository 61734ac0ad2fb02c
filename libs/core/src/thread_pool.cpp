#include "slamcast/core/thread_pool.h"

#include <algorithm>
#include <atomic>
#include <exception>
#include <memory>

namespace slamcast {

ThreadPool::ThreadPool(size_t threads) {
  if (threads == 0) threads = std::max<size_t>(1, std::thread::hardware_concurrency());
  // The caller of parallel_for works too, so one thread fewer is started.
  for (size_t i = 1; i < threads; ++i) workers_.emplace_back([this] { worker_loop(); });
}

ThreadPool::~ThreadPool() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  for (auto& t : workers_) t.join();
}

void ThreadPool::worker_loop() {
  for (;;) {
    std::function<void()> job;
    {
      std::unique_lock lock(mutex_);
      cv_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping and drained
      job = std::move(queue_.front());
      queue_.pop_front();
    }
    job();
  }
}

std::future<void> ThreadPool::submit(std::function<void()> fn) {
  auto task = std::make_shared<std::packaged_task<void()>>(std::move(fn));
  std::future<void> result = task->get_future();
  if (workers_.empty()) {
    (*task)();
    return result;
  }
  {
    std::lock_guard lock(mutex_);
    queue_.emplace_back([task] { (*task)(); });
  }
  cv_.notify_one();
  return result;
}

namespace {

// State of one parallel_for call, shared by the threads that help with it.
struct ParallelForState {
  size_t begin = 0;
  size_t end = 0;
  size_t chunk = 1;
  std::atomic<size_t> next{0};
  std::atomic<size_t> remaining_chunks{0};
  std::mutex done_mutex;
  std::condition_variable done_cv;
  std::mutex error_mutex;
  std::exception_ptr error;
  const std::function<void(size_t, size_t)>* fn = nullptr;

  // Takes chunks until none is left.
  void run() {
    for (;;) {
      const size_t start = next.fetch_add(chunk, std::memory_order_relaxed) + begin;
      if (start >= end) return;
      const size_t stop = std::min(end, start + chunk);
      try {
        (*fn)(start, stop);
      } catch (...) {
        std::lock_guard lock(error_mutex);
        if (!error) error = std::current_exception();
      }
      if (remaining_chunks.fetch_sub(1, std::memory_order_acq_rel) == 1) {
        std::lock_guard lock(done_mutex);
        done_cv.notify_all();
      }
    }
  }
};

}  // namespace

void ThreadPool::parallel_for(size_t begin, size_t end, size_t grain,
                              const std::function<void(size_t, size_t)>& fn) {
  if (end <= begin) return;
  const size_t n = end - begin;
  grain = std::max<size_t>(1, grain);
  const size_t threads = concurrency();
  if (threads == 1 || n <= grain) {
    fn(begin, end);
    return;
  }
  // About four chunks per thread balances uneven work without much overhead.
  const size_t chunk = std::max(grain, (n + 4 * threads - 1) / (4 * threads));
  const size_t chunks = (n + chunk - 1) / chunk;

  auto state = std::make_shared<ParallelForState>();
  state->begin = begin;
  state->end = end;
  state->chunk = chunk;
  state->remaining_chunks.store(chunks);
  state->fn = &fn;

  const size_t helpers = std::min(workers_.size(), chunks - 1);
  {
    std::lock_guard lock(mutex_);
    for (size_t i = 0; i < helpers; ++i) queue_.emplace_back([state] { state->run(); });
  }
  if (helpers == 1) {
    cv_.notify_one();
  } else if (helpers > 1) {
    cv_.notify_all();
  }
  state->run();
  {
    std::unique_lock lock(state->done_mutex);
    state->done_cv.wait(lock, [&] { return state->remaining_chunks.load(std::memory_order_acquire) == 0; });
  }
  if (state->error) std::rethrow_exception(state->error);
}

ThreadPool& ThreadPool::shared() {
  static ThreadPool pool;
  return pool;
}

}  // namespace slamcast
