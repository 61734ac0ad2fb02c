#pragma once
// The table's reader/writer gate: every operation holds it shared, a rehash or
// clear exclusively. A reader announces itself in a cache-line stripe of its
// own, with a plain store: the writer, which is rare, pays for the ordering with
// one membarrier(2) (every thread of the process executes a full barrier), so
// that an operation needs no atomic read-modify-write and no fence to enter and
// leave. Where membarrier is unavailable, under ThreadSanitizer (which cannot
// see it), or for threads beyond the 63 owned stripes, readers use atomic
// increments instead. The stripes also hold each thread's share of the element
// count, so leaving the gate and counting a change is one store, and of the
// erased slots that lock-free insertion leaves for the next rebuild.

#include <linux/membarrier.h>
#include <sys/syscall.h>
#include <unistd.h>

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
  static constexpr size_t kSharedStripe = kStripes - 1;  // for threads without a stripe of their own

  // Readers in the low 16 bits, the stripe's share of the element count
  // (signed) above.
  struct alignas(64) Stripe {
    std::atomic<int64_t> word{0};
    std::atomic<int64_t> erased{0};  // the stripe's share of the erased-slot count
  };
  static constexpr int kSizeShift = 16;
  static constexpr int64_t kSizeOne = int64_t{1} << kSizeShift;
  static constexpr int64_t kReaderMask = kSizeOne - 1;

  // The calling thread's stripe: owned by it alone (returned at thread exit)
  // or kSharedStripe when all are taken.
  static size_t my_stripe() {
    thread_local size_t stripe_plus_one = 0;  // constant-initialized: no TLS guard
    if (stripe_plus_one == 0) stripe_plus_one = take_stripe() + 1;
    return stripe_plus_one - 1;
  }

  void lock_shared(size_t s) {
    std::atomic<int64_t>& w = stripes_[s].word;
    for (;;) {
      if (plain(s)) {
        w.store(w.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
        std::atomic_signal_fence(std::memory_order_seq_cst);  // the light side; membarrier is the heavy one
        if (!writer_.load(std::memory_order_acquire)) return;
      } else {
        w.fetch_add(1, std::memory_order_seq_cst);
        if (!writer_.load(std::memory_order_seq_cst)) return;
      }
      unlock_shared(s, 0);
      while (writer_.load(std::memory_order_acquire)) std::this_thread::yield();
    }
  }
  // Leaves the gate and adds `size_delta` to the element count.
  void unlock_shared(size_t s, int64_t size_delta = 0) {
    add(stripes_[s].word, s, size_delta * kSizeOne - 1, std::memory_order_release);
  }

  void lock() {
    writer_mutex_.lock();
    writer_.store(true, std::memory_order_seq_cst);
    // Now every reader's announcement is visible here, or it sees writer_.
    if (membarrier_ok()) syscall(__NR_membarrier, MEMBARRIER_CMD_PRIVATE_EXPEDITED, 0, 0);
    for (auto& s : stripes_) {
      while ((s.word.load(std::memory_order_seq_cst) & kReaderMask) != 0) std::this_thread::yield();
    }
  }
  void unlock() {
    writer_.store(false, std::memory_order_release);
    writer_mutex_.unlock();
  }

  // For threads that work inside another thread's hold (bulk calls).
  void add_size(size_t s, int64_t delta) {
    if (delta != 0) add(stripes_[s].word, s, delta * kSizeOne, std::memory_order_relaxed);
  }
  void add_erased(size_t s, int64_t delta) {
    if (delta != 0) add(stripes_[s].erased, s, delta, std::memory_order_relaxed);
  }
  int64_t erased_sum() const {
    int64_t sum = base_erased_.load(std::memory_order_relaxed);
    for (const auto& s : stripes_) sum += s.erased.load(std::memory_order_relaxed);
    return sum;
  }
  // Exclusive holder only, like reset_size.
  void reset_erased() { base_erased_.fetch_add(-erased_sum(), std::memory_order_relaxed); }
  int64_t size_sum() const {
    int64_t sum = base_.load(std::memory_order_relaxed);
    for (const auto& s : stripes_) {
      const int64_t w = s.word.load(std::memory_order_relaxed);
      sum += (w - (w & kReaderMask)) / kSizeOne;
    }
    return sum;
  }
  // Exclusive holder only. The stripes belong to their threads, so the new
  // count goes into the base.
  void reset_size(int64_t value) { base_.fetch_add(value - size_sum(), std::memory_order_relaxed); }

 private:
  static bool plain(size_t s) { return s != kSharedStripe && membarrier_ok(); }

  static void add(std::atomic<int64_t>& w, size_t s, int64_t v, std::memory_order order) {
    if (plain(s)) {
      w.store(w.load(std::memory_order_relaxed) + v, order);
    } else {
      w.fetch_add(v, order);
    }
  }

  static bool membarrier_ok() {
#if defined(__SANITIZE_THREAD__)
    return false;
#else
    static const bool ok = syscall(__NR_membarrier, MEMBARRIER_CMD_REGISTER_PRIVATE_EXPEDITED, 0, 0) == 0;
    return ok;
#endif
  }

  // Stripe ownership is process-wide: stripe i of every gate belongs to the
  // same thread.
  static std::atomic<uint64_t>& taken() {
    static std::atomic<uint64_t> bits{0};
    return bits;
  }
  struct Owner {
    size_t stripe = kSharedStripe;
    ~Owner() {
      if (stripe != kSharedStripe) taken().fetch_and(~(uint64_t{1} << stripe), std::memory_order_release);
    }
  };
  static size_t take_stripe() {
    thread_local Owner owner;
    uint64_t bits = taken().load(std::memory_order_relaxed);
    for (;;) {
      const uint64_t free = ~bits & ((uint64_t{1} << kSharedStripe) - 1);
      if (free == 0) return kSharedStripe;
      const size_t s = static_cast<size_t>(__builtin_ctzll(free));
      if (taken().compare_exchange_weak(bits, bits | (uint64_t{1} << s), std::memory_order_acquire)) {
        owner.stripe = s;
        return s;
      }
    }
  }

  std::array<Stripe, kStripes> stripes_;
  std::atomic<bool> writer_{false};
  std::atomic<int64_t> base_{0};
  std::atomic<int64_t> base_erased_{0};
  std::mutex writer_mutex_;
};

class SharedGuard {
 public:
  explicit SharedGuard(Gate& g) : gate_(g), stripe_(Gate::my_stripe()) { gate_.lock_shared(stripe_); }
  ~SharedGuard() {
    gate_.add_erased(stripe_, erased_delta_);
    gate_.unlock_shared(stripe_, size_delta_);
  }
  SharedGuard(const SharedGuard&) = delete;
  SharedGuard& operator=(const SharedGuard&) = delete;
  // Counted when the guard is left.
  void add_size(int64_t delta) { size_delta_ += delta; }
  void add_erased(int64_t delta) { erased_delta_ += delta; }

 private:
  Gate& gate_;
  size_t stripe_;
  int64_t size_delta_ = 0;
  int64_t erased_delta_ = 0;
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
