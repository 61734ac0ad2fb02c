#pragma once
// Pieces shared by both table layouts: reserved key values, value words, hashing.

#include <cstdint>
#include <type_traits>

#include "slamcast/core/hash.h"
#include "slamcast/core/hd.h"
#include "slamcast/hashing/atomics.h"
#include "slamcast/hashing/types.h"

// Fully unrolls the loops over the slots of a bucket, so that a bucket read
// into registers stays there (no local-memory array on the GPU).
#if defined(__CUDACC__)
#define SLAMCAST_UNROLL _Pragma("unroll")
#else
#define SLAMCAST_UNROLL _Pragma("GCC unroll 8")
#endif

namespace slamcast::hashing::detail {

// Three key values mark slot states and are never stored as keys.
inline constexpr uint64_t kEmptyKey = ~uint64_t{0};      // never used since the last clear/rehash
inline constexpr uint64_t kErasedKey = kEmptyKey - 1;    // held a key that was removed
inline constexpr uint64_t kReservedKey = kEmptyKey - 2;  // claimed by a map insert writing its value

SLAMCAST_HD constexpr bool is_valid_key(uint64_t key) { return key < kReservedKey; }
SLAMCAST_HD constexpr bool is_free_slot(uint64_t key) { return key >= kErasedKey; }

SLAMCAST_HD constexpr uint64_t hash_key(uint64_t key) { return MixHash{}(key); }

// The value type of a set.
struct NoValue {
  SLAMCAST_HD friend constexpr bool operator==(NoValue, NoValue) { return true; }
};
template <class V>
inline constexpr bool kHasValues = !std::is_same_v<V, NoValue>;

// Values are stored as 32- or 64-bit words and read/written atomically, so a
// reader never sees half of an update.
template <atomics::Order O = atomics::Order::kRelaxed, class V>
SLAMCAST_HD SLAMCAST_FORCEINLINE V load_value(const V* p) {
  if constexpr (kHasValues<V>) {
    return atomics::load<O>(p);
  } else {
    return V{};
  }
}
template <atomics::Order O = atomics::Order::kRelaxed, class V>
SLAMCAST_HD SLAMCAST_FORCEINLINE void store_value(V* p, V v) {
  if constexpr (kHasValues<V>) atomics::store<O>(p, v);
}

SLAMCAST_HD SLAMCAST_FORCEINLINE int lowest_bit(uint32_t mask) {
#if SLAMCAST_DEVICE_PASS
  return __ffs(static_cast<int>(mask)) - 1;
#else
  return __builtin_ctz(mask);
#endif
}

// Result of one operation inside a core: the status and where the key is (or
// was) stored, -1 when nowhere.
struct Outcome {
  Status status;
  int64_t slot = -1;
};

// Size change implied by a status (inserted +1, erased -1).
SLAMCAST_HD constexpr int size_delta(Status s) {
  return s == Status::kInserted ? 1 : s == Status::kErased ? -1 : 0;
}

}  // namespace slamcast::hashing::detail
