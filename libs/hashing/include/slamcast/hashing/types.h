#pragma once
// Vocabulary of the concurrent hash tables: per-key results, layouts, options.
// Usable in host and device code.

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "slamcast/core/device.h"

namespace slamcast::hashing {

// The result of one operation on one key.
enum class Status : uint8_t {
  kInserted,    // insert: the key was absent and is now stored
  kPresent,     // insert: the key was already stored (a map keeps its old value)
  kAssigned,    // insert_or_assign / assign: the key was stored, its value replaced
  kErased,      // erase: the key was stored and is now removed
  kNotFound,    // erase / find / assign: the key is not stored
  kFound,       // find: the key is stored
  kFull,        // insert: no free slot within reach and the table may not grow; nothing changed
  kInvalidKey,  // the key is one of the three reserved values (see is_valid_key); nothing changed
};

std::string_view to_string(Status status);

// How keys are laid out in memory.
enum class Layout : uint8_t {
  // Default: 32-byte buckets of four key slots probed quadratically, one control
  // word per bucket (home lock, displaced-key count, probe bound, filter).
  kBuckets,
  // The SLAMCast paper's layout, for comparison: one entry per bucket plus
  // excess entries linked by index, a free-entry stack, a lock and an occupied
  // flag per entry.
  kPaper,
};

std::string_view to_string(Layout layout);

// How insertions of the default layout (kBuckets) claim a slot; fixed for the
// life of a table (the two must never run on one table, see the README).
enum class Insertion : uint8_t {
  // Default: no lock. An insertion claims the first empty slot along the key's
  // probe sequence by compare-and-swap; erased slots are never reused while
  // operations run, only dropped by a rebuild at the same size, which host
  // calls start themselves when erased slots crowd the table (views and device
  // calls report kFull instead: see reclaim_erased()).
  kLockFree,
  // Every insertion of a key holds the lock of the key's home bucket, and
  // reuses erased slots: for tables that keys keep entering and leaving through
  // views and that cannot be rebuilt now and then.
  kLocked,
};

std::string_view to_string(Insertion insertion);

enum class ExtractOrder : uint8_t {
  kArbitrary,  // resumes where the previous extraction stopped
  kRandom,     // starts at a random bucket: a random sample of the keys
};

// The operation of one element of apply().
enum class OpKind : uint8_t { kInsert, kInsertOrAssign, kErase, kFind };

struct TableOptions {
  // Key slots to allocate at first (rounded up to the layout's granularity).
  size_t capacity = 1024;
  Backend backend = Backend::kCpu;
  Layout layout = Layout::kBuckets;
  // kBuckets only (the paper layout always locks).
  Insertion insertion = Insertion::kLockFree;
  // When an insert finds no room: rehash into a larger table (true) or report kFull.
  bool grow = true;
  // Growth never goes beyond this many slots; inserts that would need more get kFull.
  size_t max_capacity = size_t{1} << 34;
  // Seed of the random extraction order.
  uint64_t seed = 0x5eed;
};

// What validate() found. ok == false comes with the first violated invariant.
struct ValidationReport {
  bool ok = true;
  std::string message;
  size_t keys = 0;           // keys found in the storage
  size_t displaced = 0;      // keys stored outside their home bucket (kBuckets) or in excess entries (kPaper)
  size_t longest_probe = 0;  // buckets (kBuckets) or entries (kPaper) visited to reach the farthest key
};

}  // namespace slamcast::hashing
