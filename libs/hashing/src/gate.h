#pragma once
// The table's reader/writer gate: every operation holds it shared, a rehash or
// clear exclusively. Readers announce themselves in one of 64 cache-line
// stripes (chosen per thread), so threads on different cores never write the
// same line; the stripes also hold each thread's share of the element count.

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <mutex>
#include <thread>

namespace slamcast::hashing::detail {

class Gate {
 public:
  static constexpr size_t kStripes = 64;

  struct alignas(64) Stripe {
    std::atomic<uint32_t> readers{0};
    std::atomic<int64_t> size{0};
  };

  // The calling thread's stripe (threads are spread round-robin).
  static size_t my_stripe() {
    static std::atomic<size_t> next{0};
    thread_local const size_t stripe = next.fetch_add(1, std::memory_order_relaxed) % kStripes;
    return stripe;
  }

  void lock_shared(size_t s) {
    for (;;) {
      stripes_[s].readers.fetch_add(1, std::memory_order_seq_cst);
      if (!writer_.load(std::memory_order_seq_cst)) return;
      stripes_[s].readers.fetch_sub(1, std::memory_order_release);
      while (writer_.load(std::memory_order_acquire)) std::this_thread::yield();
    }
  }
  void unlock_shared(size_t s) { stripes_[s].readers.fetch_sub(1, std::memory_order_release); }

  void lock() {
    writer_mutex_.lock();
    writer_.store(true, std::memory_order_seq_cst);
    for (auto& s : stripes_) {
      while (s.readers.load(std::memory_order_seq_cst) != 0) std::this_thread::yield();
    }
  }
  void unlock() {
    writer_.store(false, std::memory_order_release);
    writer_mutex_.unlock();
  }

  void add_size(size_t s, int64_t delta) {
    if (delta != 0) stripes_[s].size.fetch_add(delta, std::memory_order_relaxed);
  }
  int64_t size_sum() const {
    int64_t sum = 0;
    for (const auto& s : stripes_) sum += s.size.load(std::memory_order_relaxed);
    return sum;
  }
  // Exclusive holder only.
  void reset_size(int64_t value) {
    for (auto& s : stripes_) s.size.store(0, std::memory_order_relaxed);
    stripes_[0].size.store(value, std::memory_order_relaxed);
  }

 private:
  std::array<Stripe, kStripes> stripes_;
  std::atomic<bool> writer_{false};
  std::mutex writer_mutex_;
};

class SharedGuard {
 public:
  explicit SharedGuard(Gate& g) : gate_(g), stripe_(Gate::my_stripe()) { gate_.lock_shared(stripe_); }
  ~SharedGuard() { gate_.unlock_shared(stripe_); }
  SharedGuard(const SharedGuard&) = delete;
  SharedGuard& operator=(const SharedGuard&) = delete;

 private:
  Gate& gate_;
  size_t stripe_;
};

class ExclusiveGuard {
 public:
  explicit ExclusiveGuard(Gate& g) : gate_(g) { gate_.lock(); }
  ~ExclusiveGuard() { gate_.unlock(); }
  ExclusiveGuard(const ExclusiveGuard&) = delete;
  ExclusiveGuard& operator=(const ExclusiveGuard&) = delete;

 private:
  Gate& gate_;
};

}  // namespace slamcast::hashing::detail
