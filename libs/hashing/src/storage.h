#pragma once
// How each layout sizes, allocates and reads its buffers; shared by the CPU and
// CUDA backends (host code).

#include <algorithm>
#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <type_traits>

#include "slamcast/core/error.h"
#include "slamcast/hashing/detail/bucket_core.h"
#include "slamcast/hashing/detail/paper_core.h"

namespace slamcast::hashing::detail {

struct BufferSpec {
  size_t bytes = 0;
  uint8_t fill = 0;  // every byte of a fresh or cleared buffer
};

inline constexpr int kBuffers = 3;
using BufferPointers = std::array<void*, kBuffers>;

template <class Core>
struct Geometry;

template <class V>
struct Geometry<BucketCore<V>> {
  using Core = BucketCore<V>;
  static uint64_t buckets_for(size_t capacity) {
    return std::bit_ceil(std::max<uint64_t>(16, (capacity + Core::kSlots - 1) / Core::kSlots));
  }
  static size_t slots(uint64_t buckets) { return buckets * Core::kSlots; }
  static std::array<BufferSpec, kBuffers> buffers(uint64_t buckets) {
    return {{{slots(buckets) * sizeof(uint64_t), 0xFF},  // keys: all kEmptyKey
             {buckets * sizeof(uint64_t), 0},            // control words
             {kHasValues<V> ? slots(buckets) * sizeof(V) : 0, 0}}};
  }
  static Core bind(const BufferPointers& p, uint64_t buckets, Insertion insertion) {
    Core c;
    c.keys = static_cast<uint64_t*>(p[0]);
    c.ctrl = static_cast<uint64_t*>(p[1]);
    c.values = static_cast<V*>(p[2]);
    c.mask = buckets - 1;
    c.max_probe = static_cast<uint32_t>(std::min<uint64_t>(Core::kMaxProbe, buckets - 1));
    c.insertion = insertion;
    return c;
  }
  // A slot's key and value while nothing else runs.
  SLAMCAST_HD static bool read_quiescent(const Core& c, uint64_t slot, uint64_t& key, V& value) {
    key = c.keys[slot];
    if (!is_valid_key(key)) return false;
    if constexpr (kHasValues<V>) value = c.values[slot];
    return true;
  }
  static const void* home_address(const Core& c, uint64_t hv) { return c.keys + c.home(hv) * Core::kSlots; }
  // The word an insertion locks, or nullptr when it takes none.
  static const void* lock_address(const Core& c, uint64_t hv) { return c.lock_free() ? nullptr : c.ctrl + c.home(hv); }
};

template <class V>
struct Geometry<PaperCore<V>> {
  using Core = PaperCore<V>;
  // As many excess entries as buckets.
  static uint64_t buckets_for(size_t capacity) { return std::bit_ceil(std::max<uint64_t>(16, (capacity + 1) / 2)); }
  static size_t slots(uint64_t buckets) { return 2 * buckets; }
  static std::array<BufferSpec, kBuffers> buffers(uint64_t buckets) {
    return {{{slots(buckets) * sizeof(PaperEntry), 0},
             {kHasValues<V> ? slots(buckets) * sizeof(V) : 0, 0},
             {sizeof(uint64_t), 0}}};
  }
  static Core bind(const BufferPointers& p, uint64_t buckets, Insertion) {
    Core c;
    c.entries = static_cast<PaperEntry*>(p[0]);
    c.values = static_cast<V*>(p[1]);
    c.stack_taken = static_cast<uint64_t*>(p[2]);
    c.mask = buckets - 1;
    c.excess_count = buckets;
    return c;
  }
  SLAMCAST_HD static bool read_quiescent(const Core& c, uint64_t e, uint64_t& key, V& value) {
    if ((c.entries[e].flags & entry_flags::kOccupied) == 0) return false;
    key = c.entries[e].key;
    if constexpr (kHasValues<V>) value = c.values[e];
    return true;
  }
  static const void* home_address(const Core& c, uint64_t hv) { return c.entries + c.home(hv); }
  static const void* lock_address(const Core& c, uint64_t hv) { return c.entries + c.home(hv); }
};

// TableImpl::bucket_core()/paper_core(): the storage view of a table whose layout is `Layout`, or
// kFailedPrecondition when the caller asks for the other layout's view.
template <template <class> class Wanted, class V, template <class> class Layout>
Wanted<V> layout_view(const Layout<V>& core) {
  if constexpr (std::is_same_v<Wanted<V>, Layout<V>>) {
    return core;
  } else {
    constexpr bool kBucketLayout = std::is_same_v<Layout<V>, BucketCore<V>>;
    throw Error(ErrorCode::kFailedPrecondition,
                kBucketLayout ? "the table has the bucket layout" : "the table has the paper layout");
  }
}

}  // namespace slamcast::hashing::detail
