#pragma once
// When and how far a table grows or is rebuilt, for both backends.

#include <cstddef>

namespace slamcast::hashing::detail {

// Slots to rebuild with after an insertion found no room: double when the keys
// (with those waiting) would fill more than half of the table, otherwise the
// same size, which drops erased slots (kBuckets) or emptied excess entries
// (kPaper). A lock-free table crowded by `erased` slots (at least an eighth of
// it) is rebuilt at its size as long as its keys fill at most three quarters.
inline size_t next_capacity(size_t slots, size_t keys, size_t pending, size_t erased = 0) {
  const size_t after = keys + pending;
  const bool erased_crowd = erased * 8 >= slots && after * 4 <= slots * 3;
  return after * 2 > slots && !erased_crowd ? slots * 2 : slots;
}

// Lock-free insertion never reuses an erased slot. Host insertions rebuild a
// table at its size first when erased slots are at least an eighth of it and
// fewer than a quarter of its slots are still empty: probe sequences stay short
// and a rebuild costs at most eight slot visits per erasure since the last one.
inline bool crowded_by_erased(size_t slots, size_t keys, size_t erased) {
  return erased * 8 >= slots && (keys + erased) * 4 > slots * 3;
}

}  // namespace slamcast::hashing::detail
