#pragma once
// Atomic operations on plain memory, for code shared by host threads and CUDA
// threads. The host build uses std::atomic_ref; the device pass of nvcc emits
// PTX atomics and strong loads/stores at GPU scope (the L2 is the point of
// coherence, so these never read a stale L1 line).

#include <cstdint>

#include "slamcast/core/hd.h"

#if !SLAMCAST_DEVICE_PASS
#include <atomic>
#include <thread>
#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif
#endif

namespace slamcast::hashing::atomics {

enum class Order { kRelaxed, kAcquire, kRelease, kAcqRel };

#if !SLAMCAST_DEVICE_PASS
template <Order O>
constexpr std::memory_order to_std() {
  if constexpr (O == Order::kRelaxed) return std::memory_order_relaxed;
  if constexpr (O == Order::kAcquire) return std::memory_order_acquire;
  if constexpr (O == Order::kRelease) return std::memory_order_release;
  return std::memory_order_acq_rel;
}
// The ordering of the failure path of a compare-exchange (no release part).
template <Order O>
constexpr std::memory_order to_std_load() {
  if constexpr (O == Order::kAcquire || O == Order::kAcqRel) return std::memory_order_acquire;
  return std::memory_order_relaxed;
}
#endif

template <Order O = Order::kRelaxed>
SLAMCAST_HD SLAMCAST_FORCEINLINE uint64_t load(const uint64_t* p) {
#if SLAMCAST_DEVICE_PASS
  static_assert(O == Order::kRelaxed || O == Order::kAcquire);
  uint64_t v;
  if constexpr (O == Order::kRelaxed) {
    asm volatile("ld.relaxed.gpu.u64 %0, [%1];" : "=l"(v) : "l"(p) : "memory");
  } else {
    asm volatile("ld.acquire.gpu.u64 %0, [%1];" : "=l"(v) : "l"(p) : "memory");
  }
  return v;
#else
  return std::atomic_ref<uint64_t>(*const_cast<uint64_t*>(p)).load(to_std<O>());
#endif
}

template <Order O = Order::kRelaxed>
SLAMCAST_HD SLAMCAST_FORCEINLINE uint32_t load(const uint32_t* p) {
#if SLAMCAST_DEVICE_PASS
  static_assert(O == Order::kRelaxed || O == Order::kAcquire);
  uint32_t v;
  if constexpr (O == Order::kRelaxed) {
    asm volatile("ld.relaxed.gpu.u32 %0, [%1];" : "=r"(v) : "l"(p) : "memory");
  } else {
    asm volatile("ld.acquire.gpu.u32 %0, [%1];" : "=r"(v) : "l"(p) : "memory");
  }
  return v;
#else
  return std::atomic_ref<uint32_t>(*const_cast<uint32_t*>(p)).load(to_std<O>());
#endif
}

// Two adjacent 64-bit words (p 16-byte aligned) in one 16-byte access on the
// device; each word is read atomically, the pair is not a snapshot.
SLAMCAST_HD SLAMCAST_FORCEINLINE void load_pair(const uint64_t* p, uint64_t& a, uint64_t& b) {
#if SLAMCAST_DEVICE_PASS
  asm volatile("ld.relaxed.gpu.v2.u64 {%0, %1}, [%2];" : "=l"(a), "=l"(b) : "l"(p) : "memory");
#else
  a = load(p);
  b = load(p + 1);
#endif
}

// Plain loads, for data that no thread changes while they run (a table read
// by a kernel launched after the last change to it): no ordering, and kernels
// may serve them from the L1 / read-only data cache instead of the L2.
SLAMCAST_HD SLAMCAST_FORCEINLINE uint64_t load_unchanging(const uint64_t* p) {
#if SLAMCAST_DEVICE_PASS
  return __ldg(reinterpret_cast<const unsigned long long*>(p));
#else
  return *p;
#endif
}
SLAMCAST_HD SLAMCAST_FORCEINLINE uint32_t load_unchanging(const uint32_t* p) {
#if SLAMCAST_DEVICE_PASS
  return __ldg(reinterpret_cast<const unsigned int*>(p));
#else
  return *p;
#endif
}
// Two adjacent unchanging 64-bit words (p 16-byte aligned) in one access.
SLAMCAST_HD SLAMCAST_FORCEINLINE void load_pair_unchanging(const uint64_t* p, uint64_t& a, uint64_t& b) {
#if SLAMCAST_DEVICE_PASS
  const ulonglong2 v = __ldg(reinterpret_cast<const ulonglong2*>(p));
  a = v.x;
  b = v.y;
#else
  a = p[0];
  b = p[1];
#endif
}

template <Order O = Order::kRelaxed>
SLAMCAST_HD SLAMCAST_FORCEINLINE void store(uint64_t* p, uint64_t v) {
#if SLAMCAST_DEVICE_PASS
  static_assert(O == Order::kRelaxed || O == Order::kRelease);
  if constexpr (O == Order::kRelaxed) {
    asm volatile("st.relaxed.gpu.u64 [%0], %1;" ::"l"(p), "l"(v) : "memory");
  } else {
    asm volatile("st.release.gpu.u64 [%0], %1;" ::"l"(p), "l"(v) : "memory");
  }
#else
  std::atomic_ref<uint64_t>(*p).store(v, to_std<O>());
#endif
}

template <Order O = Order::kRelaxed>
SLAMCAST_HD SLAMCAST_FORCEINLINE void store(uint32_t* p, uint32_t v) {
#if SLAMCAST_DEVICE_PASS
  static_assert(O == Order::kRelaxed || O == Order::kRelease);
  if constexpr (O == Order::kRelaxed) {
    asm volatile("st.relaxed.gpu.u32 [%0], %1;" ::"l"(p), "r"(v) : "memory");
  } else {
    asm volatile("st.release.gpu.u32 [%0], %1;" ::"l"(p), "r"(v) : "memory");
  }
#else
  std::atomic_ref<uint32_t>(*p).store(v, to_std<O>());
#endif
}

// Compare-and-swap; on failure `expected` receives the current value.
template <Order O = Order::kAcqRel>
SLAMCAST_HD SLAMCAST_FORCEINLINE bool cas(uint64_t* p, uint64_t& expected, uint64_t desired) {
#if SLAMCAST_DEVICE_PASS
  uint64_t old;
  if constexpr (O == Order::kRelaxed) {
    asm volatile("atom.relaxed.gpu.cas.b64 %0, [%1], %2, %3;" : "=l"(old) : "l"(p), "l"(expected), "l"(desired) : "memory");
  } else if constexpr (O == Order::kAcquire) {
    asm volatile("atom.acquire.gpu.cas.b64 %0, [%1], %2, %3;" : "=l"(old) : "l"(p), "l"(expected), "l"(desired) : "memory");
  } else if constexpr (O == Order::kRelease) {
    asm volatile("atom.release.gpu.cas.b64 %0, [%1], %2, %3;" : "=l"(old) : "l"(p), "l"(expected), "l"(desired) : "memory");
  } else {
    asm volatile("atom.acq_rel.gpu.cas.b64 %0, [%1], %2, %3;" : "=l"(old) : "l"(p), "l"(expected), "l"(desired) : "memory");
  }
  const bool ok = old == expected;
  expected = old;
  return ok;
#else
  return std::atomic_ref<uint64_t>(*p).compare_exchange_strong(expected, desired, to_std<O>(), to_std_load<O>());
#endif
}

template <Order O = Order::kAcqRel>
SLAMCAST_HD SLAMCAST_FORCEINLINE bool cas(uint32_t* p, uint32_t& expected, uint32_t desired) {
#if SLAMCAST_DEVICE_PASS
  uint32_t old;
  if constexpr (O == Order::kRelaxed) {
    asm volatile("atom.relaxed.gpu.cas.b32 %0, [%1], %2, %3;" : "=r"(old) : "l"(p), "r"(expected), "r"(desired) : "memory");
  } else if constexpr (O == Order::kAcquire) {
    asm volatile("atom.acquire.gpu.cas.b32 %0, [%1], %2, %3;" : "=r"(old) : "l"(p), "r"(expected), "r"(desired) : "memory");
  } else if constexpr (O == Order::kRelease) {
    asm volatile("atom.release.gpu.cas.b32 %0, [%1], %2, %3;" : "=r"(old) : "l"(p), "r"(expected), "r"(desired) : "memory");
  } else {
    asm volatile("atom.acq_rel.gpu.cas.b32 %0, [%1], %2, %3;" : "=r"(old) : "l"(p), "r"(expected), "r"(desired) : "memory");
  }
  const bool ok = old == expected;
  expected = old;
  return ok;
#else
  return std::atomic_ref<uint32_t>(*p).compare_exchange_strong(expected, desired, to_std<O>(), to_std_load<O>());
#endif
}

// Read-modify-write operations returning the previous value.
#if SLAMCAST_DEVICE_PASS
#define SLAMCAST_ATOMIC_RMW(NAME, PTXOP, TYPE, BITS, REG)                                                 \
  template <Order O = Order::kRelaxed>                                                                   \
  __device__ SLAMCAST_FORCEINLINE TYPE NAME(TYPE* p, TYPE v) {                                          \
    TYPE old;                                                                                            \
    if constexpr (O == Order::kRelaxed) {                                                                \
      asm volatile("atom.relaxed.gpu." PTXOP "." BITS " %0, [%1], %2;" : "=" REG(old) : "l"(p), REG(v) : "memory"); \
    } else if constexpr (O == Order::kAcquire) {                                                         \
      asm volatile("atom.acquire.gpu." PTXOP "." BITS " %0, [%1], %2;" : "=" REG(old) : "l"(p), REG(v) : "memory"); \
    } else if constexpr (O == Order::kRelease) {                                                         \
      asm volatile("atom.release.gpu." PTXOP "." BITS " %0, [%1], %2;" : "=" REG(old) : "l"(p), REG(v) : "memory"); \
    } else {                                                                                             \
      asm volatile("atom.acq_rel.gpu." PTXOP "." BITS " %0, [%1], %2;" : "=" REG(old) : "l"(p), REG(v) : "memory"); \
    }                                                                                                    \
    return old;                                                                                          \
  }
SLAMCAST_ATOMIC_RMW(fetch_add, "add", uint64_t, "u64", "l")
SLAMCAST_ATOMIC_RMW(fetch_add, "add", uint32_t, "u32", "r")
SLAMCAST_ATOMIC_RMW(fetch_or, "or", uint64_t, "b64", "l")
SLAMCAST_ATOMIC_RMW(fetch_or, "or", uint32_t, "b32", "r")
SLAMCAST_ATOMIC_RMW(fetch_and, "and", uint64_t, "b64", "l")
SLAMCAST_ATOMIC_RMW(fetch_and, "and", uint32_t, "b32", "r")
#undef SLAMCAST_ATOMIC_RMW
#else
template <Order O = Order::kRelaxed, class T>
inline T fetch_add(T* p, T v) {
  return std::atomic_ref<T>(*p).fetch_add(v, to_std<O>());
}
template <Order O = Order::kRelaxed, class T>
inline T fetch_or(T* p, T v) {
  return std::atomic_ref<T>(*p).fetch_or(v, to_std<O>());
}
template <Order O = Order::kRelaxed, class T>
inline T fetch_and(T* p, T v) {
  return std::atomic_ref<T>(*p).fetch_and(v, to_std<O>());
}
#endif

// Backs off in a spin loop; `round` counts the failed attempts so far.
SLAMCAST_HD SLAMCAST_FORCEINLINE void backoff(uint32_t round) {
#if SLAMCAST_DEVICE_PASS
  __nanosleep(round < 8 ? 32u << round : 4096u);
#else
  if (round < 16) {
#if defined(__x86_64__) || defined(__i386__)
    _mm_pause();
#endif
  } else {
    // More threads than cores: let the holder of the lock run.
    std::this_thread::yield();
  }
#endif
}

}  // namespace slamcast::hashing::atomics
