#pragma once
// When and how far a table grows, for both backends.

#include <cstddef>

namespace slamcast::hashing::detail {

// Slots to rebuild with after an insertion found no room: double when the keys
// (with those waiting) would fill more than half of the table, otherwise the
// same size, which drops erased slots (kBuckets) or emptied excess entries (kPaper).
inline size_t next_capacity(size_t slots, size_t keys, size_t pending) {
  return (keys + pending) * 2 > slots ? slots * 2 : slots;
}

}  // namespace slamcast::hashing::detail
