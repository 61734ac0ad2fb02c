#pragma once
// The invariants of both layouts, checked on host copies of the storage while
// no operation runs.

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "slamcast/hashing/detail/bucket_core.h"
#include "slamcast/hashing/detail/paper_core.h"
#include "slamcast/hashing/types.h"

namespace slamcast::hashing::detail {

inline std::string hex(uint64_t v) {
  char buf[24];
  snprintf(buf, sizeof buf, "0x%llx", static_cast<unsigned long long>(v));
  return buf;
}

// Shared tail: uniqueness and size.
inline bool check_keys(std::vector<uint64_t>& keys, size_t expected_size, ValidationReport& r) {
  std::sort(keys.begin(), keys.end());
  const auto dup = std::adjacent_find(keys.begin(), keys.end());
  if (dup != keys.end()) {
    r.ok = false;
    r.message = "key " + hex(*dup) + " is stored twice";
    return false;
  }
  r.keys = keys.size();
  if (keys.size() != expected_size) {
    r.ok = false;
    r.message = "size() is " + std::to_string(expected_size) + " but the storage holds " + std::to_string(keys.size()) +
                " keys";
    return false;
  }
  return true;
}

// `expected_erased`: the erased-slot count a lock-free table keeps (its
// kErased slots must number exactly that), or kUntracked.
inline constexpr size_t kUntracked = ~size_t{0};

template <class V>
ValidationReport validate_core(const BucketCore<V>& c, size_t expected_size, size_t expected_erased = kUntracked) {
  using Core = BucketCore<V>;
  ValidationReport r;
  auto fail = [&](const std::string& m) {
    r.ok = false;
    r.message = m;
    return r;
  };
  const uint64_t buckets = c.bucket_count();
  std::vector<uint32_t> displaced(buckets, 0);
  std::vector<uint64_t> keys;
  keys.reserve(expected_size);
  auto bucket_has_empty = [&](uint64_t b) {
    for (uint32_t s = 0; s < Core::kSlots; ++s) {
      if (c.keys[b * Core::kSlots + s] == kEmptyKey) return true;
    }
    return false;
  };
  for (uint64_t b = 0; b < buckets; ++b) {
    if (c.ctrl[b] & ctrl::kLock) return fail("bucket " + std::to_string(b) + " is still locked");
  }
  size_t erased = 0;
  for (uint64_t slot = 0; slot < c.slot_count(); ++slot) {
    const uint64_t k = c.keys[slot];
    if (k == kReservedKey) return fail("slot " + std::to_string(slot) + " is still reserved by an insertion");
    erased += k == kErasedKey;
    if (!is_valid_key(k)) continue;
    keys.push_back(k);
    const uint64_t hv = hash_key(k);
    const uint64_t h = c.home(hv);
    const uint64_t b = slot / Core::kSlots;
    r.longest_probe = std::max<size_t>(r.longest_probe, 1);
    if (b == h) continue;
    uint32_t i = 1;
    while (i <= c.max_probe && c.probe(h, i) != b) ++i;
    if (i > c.max_probe) {
      return fail("key " + hex(k) + " in bucket " + std::to_string(b) + " is not on the probe sequence of its home bucket " +
                  std::to_string(h));
    }
    for (uint32_t j = 0; j < i; ++j) {
      if (bucket_has_empty(c.probe(h, j))) {
        return fail("key " + hex(k) + " is unreachable: bucket " + std::to_string(c.probe(h, j)) +
                    " before it on its probe sequence has an empty slot");
      }
    }
    const uint64_t w = c.ctrl[h];
    if (ctrl::probe_bound(w) < i) return fail("key " + hex(k) + " lies beyond the probe bound of its home bucket");
    if ((w & Core::filter_bit(hv)) == 0) return fail("key " + hex(k) + " is missing from its home bucket's filter");
    ++displaced[h];
    ++r.displaced;
    r.longest_probe = std::max<size_t>(r.longest_probe, i + 1);
  }
  for (uint64_t h = 0; h < buckets; ++h) {
    const uint32_t counted = ctrl::count(c.ctrl[h], c.lock_free());
    if (counted != displaced[h]) {
      return fail("bucket " + std::to_string(h) + " counts " + std::to_string(counted) +
                  " displaced keys but " + std::to_string(displaced[h]) + " are stored");
    }
  }
  if (expected_erased != kUntracked && erased != expected_erased) {
    return fail("the table counts " + std::to_string(expected_erased) + " erased slots but " + std::to_string(erased) +
                " are erased");
  }
  check_keys(keys, expected_size, r);
  return r;
}

template <class V>
ValidationReport validate_core(const PaperCore<V>& c, size_t expected_size, size_t = kUntracked) {
  ValidationReport r;
  auto fail = [&](const std::string& m) {
    r.ok = false;
    r.message = m;
    return r;
  };
  const uint64_t n = c.bucket_count();
  const uint64_t taken = std::min<uint64_t>(*c.stack_taken, c.excess_count);
  std::vector<uint8_t> reached(c.slot_count(), 0);
  std::vector<uint64_t> keys;
  keys.reserve(expected_size);
  for (uint64_t h = 0; h < n; ++h) {
    uint64_t e = h;
    size_t length = 0;
    for (;;) {
      if (reached[e]) return fail("entry " + std::to_string(e) + " is on two chains or on a loop");
      reached[e] = 1;
      ++length;
      const PaperEntry& entry = c.entries[e];
      if (entry.flags & entry_flags::kLock) return fail("entry " + std::to_string(e) + " is still locked");
      if (entry.flags & entry_flags::kOccupied) {
        if (c.home(hash_key(entry.key)) != h) {
          return fail("key " + hex(entry.key) + " is on the chain of bucket " + std::to_string(h) + ", not its own");
        }
        if (!is_valid_key(entry.key)) return fail("entry " + std::to_string(e) + " holds a reserved key value");
        keys.push_back(entry.key);
        if (e >= n) ++r.displaced;
        r.longest_probe = std::max(r.longest_probe, length);
      }
      if (entry.next == 0) break;
      if (entry.next < n || entry.next >= n + taken) {
        return fail("entry " + std::to_string(e) + " links to entry " + std::to_string(entry.next) +
                    ", which was never taken from the free-entry stack");
      }
      e = entry.next;
    }
  }
  for (uint64_t e = n; e < c.slot_count(); ++e) {
    if (e < n + taken) {
      if (!reached[e]) return fail("excess entry " + std::to_string(e) + " left the free-entry stack but is on no chain");
    } else if (c.entries[e].flags != 0 || c.entries[e].next != 0) {
      return fail("excess entry " + std::to_string(e) + " is still on the free-entry stack but in use");
    }
  }
  check_keys(keys, expected_size, r);
  return r;
}

}  // namespace slamcast::hashing::detail
