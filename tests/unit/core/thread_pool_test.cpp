#include "slamcast/core/thread_pool.h"

#include <gtest/gtest.h>

#include <atomic>
#include <numeric>
#include <stdexcept>
#include <vector>

namespace slamcast {
namespace {

TEST(ThreadPool, ParallelForVisitsEveryIndexOnce) {
  ThreadPool pool(4);
  std::vector<std::atomic<int>> hits(100003);
  pool.parallel_for(0, hits.size(), 7, [&](size_t b, size_t e) {
    for (size_t i = b; i < e; ++i) hits[i].fetch_add(1, std::memory_order_relaxed);
  });
  for (auto& h : hits) ASSERT_EQ(h.load(), 1);
}

TEST(ThreadPool, ParallelForRethrowsTheFirstException) {
  ThreadPool pool(3);
  EXPECT_THROW(pool.parallel_for(0, 1000, 1,
                                 [](size_t b, size_t) {
                                   if (b >= 500) throw std::runtime_error("boom");
                                 }),
               std::runtime_error);
  // The pool still works afterwards.
  std::atomic<size_t> sum{0};
  pool.parallel_for(0, 100, 1, [&](size_t b, size_t e) { sum += e - b; });
  EXPECT_EQ(sum.load(), 100u);
}

TEST(ThreadPool, NestedAndConcurrentCallsComplete) {
  ThreadPool pool(2);
  std::atomic<size_t> total{0};
  std::vector<std::future<void>> futures;
  for (int t = 0; t < 4; ++t) {
    futures.push_back(pool.submit([&] {
      pool.parallel_for(0, 64, 1, [&](size_t b, size_t e) {
        pool.parallel_for(0, 10, 1, [&](size_t b2, size_t e2) { total += (e - b) * (e2 - b2); });
      });
    }));
  }
  for (auto& f : futures) f.get();
  EXPECT_EQ(total.load(), 4u * 64u * 10u);
}

TEST(ThreadPool, SingleThreadPoolRunsInline) {
  ThreadPool pool(1);
  EXPECT_EQ(pool.concurrency(), 1u);
  int calls = 0;
  pool.parallel_for(0, 10, 1, [&](size_t b, size_t e) { calls += static_cast<int>(e - b); });
  EXPECT_EQ(calls, 10);
  bool ran = false;
  pool.submit([&] { ran = true; }).get();
  EXPECT_TRUE(ran);
}

}  // namespace
}  // namespace slamcast
