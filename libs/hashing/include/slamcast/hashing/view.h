#pragma once
// Views of a hash set / map for code that runs inside CUDA kernels (or on host
// threads, for a CPU table): trivially copyable, passed to a kernel by value.
// Compiles with g++ and nvcc.
//
//   auto view = blocks.view();                   // HashMap<BlockKey, uint32_t>, CUDA backend
//   my_kernel<<<grid, block>>>(view, ...);
//   __global__ void my_kernel(slamcast::hashing::MapView<BlockKey, uint32_t> view, ...) {
//     uint32_t id;
//     if (!view.find(key, &id)) view.find_or_insert(key, [&] { return allocate_block(); }, &id);
//   }
//
// Every operation is safe against any other running at the same time. A view
// never grows or rebuilds its table: an insertion that finds no room returns
// kFull and changes nothing; the host then calls reclaim_erased() (a lock-free
// table whose erased slots crowd the probe sequence: insertion never reuses
// them) or grows the table (rehash / reserve), and takes a new view. A view is
// invalidated by every host call that may rehash: insert with host spans,
// reserve, rehash, reclaim_erased, clear.

#include <cstdint>
#include <cstring>
#include <type_traits>

#include "slamcast/core/block_key.h"
#include "slamcast/core/hd.h"
#include "slamcast/hashing/detail/bucket_core.h"
#include "slamcast/hashing/detail/paper_core.h"
#include "slamcast/hashing/types.h"

namespace slamcast::hashing {

// Keys: plain 64-bit integers or packed block coordinates.
template <class Key>
struct KeyTraits;
template <>
struct KeyTraits<uint64_t> {
  SLAMCAST_HD static constexpr uint64_t to_word(uint64_t k) { return k; }
  SLAMCAST_HD static constexpr uint64_t from_word(uint64_t w) { return w; }
};
template <>
struct KeyTraits<BlockKey> {
  SLAMCAST_HD static constexpr uint64_t to_word(BlockKey k) { return k.packed(); }
  SLAMCAST_HD static constexpr BlockKey from_word(uint64_t w) { return BlockKey(w); }
};

// Whether `key` can be stored: all keys but the three largest 64-bit values
// (BlockKey::invalid() is one of them).
template <class Key>
SLAMCAST_HD constexpr bool is_valid_key(Key key) {
  return detail::is_valid_key(KeyTraits<Key>::to_word(key));
}

namespace detail {

// Values are stored as one 32- or 64-bit word.
template <class Value>
using ValueWord = std::conditional_t<sizeof(Value) == 4, uint32_t, uint64_t>;

template <class Value>
inline constexpr bool kStorableValue =
    std::is_trivially_copyable_v<Value> && (sizeof(Value) == 4 || sizeof(Value) == 8);

template <class To, class From>
SLAMCAST_HD SLAMCAST_FORCEINLINE To word_cast(const From& from) {
  static_assert(sizeof(To) == sizeof(From));
  if constexpr (std::is_same_v<To, From>) {
    return from;
  } else {
    To to;
    memcpy(&to, &from, sizeof(To));
    return to;
  }
}

template <Layout L, class V>
using CoreFor = std::conditional_t<L == Layout::kBuckets, BucketCore<V>, PaperCore<V>>;

// A table's counters, kept by every operation: [0] the keys stored, [1] the
// erased slots waiting for the next rebuild (lock-free bucket tables only).
inline constexpr int kSizeCounter = 0;
inline constexpr int kErasedCounter = 1;
inline constexpr int kCounters = 2;

// Whether removals leave slots that only a rebuild frees (and are counted).
template <class Core>
SLAMCAST_HD constexpr bool counts_erased(const Core& core) {
  if constexpr (Core::kLayout == Layout::kBuckets) {
    return core.lock_free();
  } else {
    return false;
  }
}

// Counts the result of one operation; in kernels one atomic per counter and
// group of converged threads.
SLAMCAST_HD SLAMCAST_FORCEINLINE void count_result(uint64_t* counters, Status s, bool erased_counted) {
  const int size = size_delta(s);
  const int erased = erased_counted && s == Status::kErased ? 1 : 0;
#if SLAMCAST_DEVICE_PASS
  // The threads that arrive together sum their changes; the lowest adds.
  const unsigned mask = __activemask();
  const int size_sum = __reduce_add_sync(mask, size);
  const int erased_sum = __reduce_add_sync(mask, erased);
  unsigned lane;
  asm("mov.u32 %0, %%laneid;" : "=r"(lane));
  if (lane == static_cast<unsigned>(__ffs(static_cast<int>(mask)) - 1)) {
    if (size_sum != 0) {
      atomics::fetch_add(counters + kSizeCounter, static_cast<uint64_t>(static_cast<int64_t>(size_sum)));
    }
    if (erased_sum != 0) atomics::fetch_add(counters + kErasedCounter, static_cast<uint64_t>(erased_sum));
  }
#else
  if (size != 0) atomics::fetch_add(counters + kSizeCounter, static_cast<uint64_t>(static_cast<int64_t>(size)));
  if (erased != 0) atomics::fetch_add(counters + kErasedCounter, uint64_t{1});
#endif
}

}  // namespace detail

template <class Key, Layout L = Layout::kBuckets>
class SetView {
 public:
  using Core = detail::CoreFor<L, detail::NoValue>;
  SetView() = default;
  SetView(const Core& core, uint64_t* counters) : core_(core), counters_(counters) {}

  // kInserted, kPresent, kFull or kInvalidKey.
  SLAMCAST_HD Status insert(Key key) {
    const uint64_t w = KeyTraits<Key>::to_word(key);
    if (!detail::is_valid_key(w)) return Status::kInvalidKey;
    const Status s =
        core_.template upsert<detail::UpsertMode::kInsert>(w, detail::hash_key(w), [] { return detail::NoValue{}; })
            .status;
    detail::count_result(counters_, s, detail::counts_erased(core_));
    return s;
  }
  // kErased, kNotFound or kInvalidKey.
  SLAMCAST_HD Status erase(Key key) {
    const uint64_t w = KeyTraits<Key>::to_word(key);
    if (!detail::is_valid_key(w)) return Status::kInvalidKey;
    const Status s = core_.erase(w, detail::hash_key(w)).status;
    detail::count_result(counters_, s, detail::counts_erased(core_));
    return s;
  }
  SLAMCAST_HD bool contains(Key key) const {
    const uint64_t w = KeyTraits<Key>::to_word(key);
    return detail::is_valid_key(w) && core_.locate(w, detail::hash_key(w)).status == Status::kFound;
  }

  const Core& core() const { return core_; }

 private:
  Core core_{};
  uint64_t* counters_ = nullptr;  // detail::kCounters words
};

template <class Key, class Value, Layout L = Layout::kBuckets>
class MapView {
  static_assert(detail::kStorableValue<Value>, "map values are trivially copyable and 4 or 8 bytes");

 public:
  using Word = detail::ValueWord<Value>;
  using Core = detail::CoreFor<L, Word>;
  MapView() = default;
  MapView(const Core& core, uint64_t* counters) : core_(core), counters_(counters) {}

  // kInserted, kPresent (value unchanged), kFull or kInvalidKey.
  SLAMCAST_HD Status insert(Key key, Value value) { return upsert<detail::UpsertMode::kInsert>(key, value); }
  // kInserted, kAssigned, kFull or kInvalidKey.
  SLAMCAST_HD Status insert_or_assign(Key key, Value value) {
    return upsert<detail::UpsertMode::kInsertOrAssign>(key, value);
  }
  // kAssigned, kNotFound or kInvalidKey.
  SLAMCAST_HD Status assign(Key key, Value value) { return upsert<detail::UpsertMode::kAssign>(key, value); }

  // The stored value in *value (kPresent), or stores make_value() (kInserted;
  // make_value is called at most once and only then); kFull / kInvalidKey.
  template <class MakeValue>
  SLAMCAST_HD Status find_or_insert(Key key, MakeValue&& make_value, Value* value) {
    const uint64_t w = KeyTraits<Key>::to_word(key);
    if (!detail::is_valid_key(w)) return Status::kInvalidKey;
    const uint64_t hv = detail::hash_key(w);
    for (;;) {
      Word found;
      if (core_.find(w, hv, &found) == Status::kFound) {
        *value = detail::word_cast<Value>(found);
        return Status::kPresent;
      }
      Value made{};
      const Status s = core_.template upsert<detail::UpsertMode::kInsert>(w, hv, [&] {
                               made = make_value();
                               return detail::word_cast<Word>(made);
                             }).status;
      if (s == Status::kInserted) {
        detail::count_result(counters_, s, false);
        *value = made;
        return s;
      }
      if (s != Status::kPresent) return s;
      // Present but removed before we could read it: look again.
    }
  }

  // kErased, kNotFound or kInvalidKey.
  SLAMCAST_HD Status erase(Key key) {
    const uint64_t w = KeyTraits<Key>::to_word(key);
    if (!detail::is_valid_key(w)) return Status::kInvalidKey;
    const Status s = core_.erase(w, detail::hash_key(w)).status;
    detail::count_result(counters_, s, detail::counts_erased(core_));
    return s;
  }
  // True and *value when stored.
  SLAMCAST_HD bool find(Key key, Value* value) const {
    const uint64_t w = KeyTraits<Key>::to_word(key);
    if (!detail::is_valid_key(w)) return false;
    Word found;
    if (core_.find(w, detail::hash_key(w), &found) != Status::kFound) return false;
    *value = detail::word_cast<Value>(found);
    return true;
  }
  SLAMCAST_HD bool contains(Key key) const {
    const uint64_t w = KeyTraits<Key>::to_word(key);
    return detail::is_valid_key(w) && core_.locate(w, detail::hash_key(w)).status == Status::kFound;
  }
  // find() for code during which no thread changes the table: in a kernel
  // launched after the last change (stream order) and before the next, or on
  // host threads between changes. Plain, cacheable loads: lookups by many
  // threads of the same keys are served from the L1 instead of the L2.
  // Undefined while the table changes.
  SLAMCAST_HD bool find_unchanging(Key key, Value* value) const {
    const uint64_t w = KeyTraits<Key>::to_word(key);
    if (!detail::is_valid_key(w)) return false;
    if constexpr (L == Layout::kBuckets) {
      Word found;
      if (core_.find_unchanging(w, detail::hash_key(w), &found) != Status::kFound) return false;
      *value = detail::word_cast<Value>(found);
      return true;
    } else {
      return find(key, value);
    }
  }

  const Core& core() const { return core_; }

 private:
  template <detail::UpsertMode M>
  SLAMCAST_HD Status upsert(Key key, Value value) {
    const uint64_t w = KeyTraits<Key>::to_word(key);
    if (!detail::is_valid_key(w)) return Status::kInvalidKey;
    const Word v = detail::word_cast<Word>(value);
    const Status s = core_.template upsert<M>(w, detail::hash_key(w), [v] { return v; }).status;
    detail::count_result(counters_, s, detail::counts_erased(core_));
    return s;
  }

  Core core_{};
  uint64_t* counters_ = nullptr;  // detail::kCounters words
};

}  // namespace slamcast::hashing
