#pragma once
// The SLAMCast paper's layout (Layout::kPaper, section 5), kept for comparison:
// one entry per bucket plus a pool of excess entries that extend a bucket's
// chain through `next` links, a free-entry stack handing out excess entries, and
// a lock and an occupied flag per entry. Like the default layout it is written
// once for host threads and CUDA threads.
//
// Differences from the paper, each closing a race (libs/hashing/README.md):
//  * every insertion of a key holds the lock of the key's bucket entry while it
//    re-scans the whole chain and then fills the first unoccupied entry or
//    appends to the tail, so two inserters of one key cannot both miss the other;
//  * removal clears the occupied flag but never unlinks the entry or returns it
//    to the stack while operations run (links only ever grow): a lookup parked
//    on an entry can always follow its link. Unoccupied entries of a chain are
//    reused by later insertions into that chain; a rehash compacts;
//  * flags carry a version bumped whenever an entry changes occupant, so a
//    lock-free reader can tell whether the key (and value) it read belong together.

#include "slamcast/hashing/detail/bucket_core.h"
#include "slamcast/hashing/detail/common.h"

namespace slamcast::hashing::detail {

struct alignas(16) PaperEntry {
  uint64_t key;
  uint32_t next;   // index of the next entry of the chain, 0 = end (entry 0 is a bucket, never a successor)
  uint32_t flags;  // bit 0 lock, bit 1 occupied, bits 2-31 version
};
static_assert(sizeof(PaperEntry) == 16);

namespace entry_flags {
inline constexpr uint32_t kLock = 1;
inline constexpr uint32_t kOccupied = 2;
inline constexpr uint32_t kVersionOne = 4;
// Same lock state, next version, occupied or not.
SLAMCAST_HD constexpr uint32_t next_state(uint32_t f, bool occupied) {
  return (((f & ~(kLock | kOccupied)) + kVersionOne) | (f & kLock)) | (occupied ? kOccupied : 0u);
}
}  // namespace entry_flags

template <class V>
struct PaperCore {
  static constexpr Layout kLayout = Layout::kPaper;
  static constexpr bool kMap = kHasValues<V>;

  PaperEntry* entries = nullptr;  // bucket entries, then excess entries
  V* values = nullptr;            // one per entry (maps only)
  uint64_t* stack_taken = nullptr;  // excess entries popped so far (may pass excess_count by failed pops)
  uint64_t mask = 0;              // bucket count - 1
  uint64_t excess_count = 0;

  SLAMCAST_HD uint64_t bucket_count() const { return mask + 1; }
  SLAMCAST_HD uint64_t slot_count() const { return mask + 1 + excess_count; }
  SLAMCAST_HD uint64_t home(uint64_t hv) const { return hv & mask; }

  SLAMCAST_HD uint32_t* flags_of(uint64_t e) const { return &entries[e].flags; }
  SLAMCAST_HD uint32_t* next_of(uint64_t e) const { return &entries[e].next; }
  SLAMCAST_HD uint64_t* key_of(uint64_t e) const { return &entries[e].key; }

  // Reads an occupied entry's key (and value) such that they belong to one
  // occupant: the flags read before and after agree. False when unoccupied.
  SLAMCAST_HD bool read_occupied(uint64_t e, uint64_t& key, V* value) const {
    for (;;) {
      const uint32_t before = atomics::load<atomics::Order::kAcquire>(flags_of(e));
      if ((before & entry_flags::kOccupied) == 0) return false;
      key = atomics::load<atomics::Order::kAcquire>(key_of(e));
      // Acquire loads keep the second flags read after the key and value reads.
      if constexpr (kMap) {
        if (value) *value = load_value<atomics::Order::kAcquire>(values + e);
      }
      const uint32_t after = atomics::load<atomics::Order::kAcquire>(flags_of(e));
      if (((before ^ after) & ~entry_flags::kLock) == 0) return true;
    }
  }

  SLAMCAST_HD Outcome locate(uint64_t key, uint64_t hv, V* value = nullptr) const {
    uint64_t e = home(hv);
    for (;;) {
      uint64_t k;
      if (read_occupied(e, k, value) && k == key) return {Status::kFound, static_cast<int64_t>(e)};
      const uint32_t n = atomics::load<atomics::Order::kAcquire>(next_of(e));
      if (n == 0) return {Status::kNotFound};
      e = n;
    }
  }

  SLAMCAST_HD Status find(uint64_t key, uint64_t hv, V* value) const { return locate(key, hv, value).status; }

  template <UpsertMode M, class MakeValue>
  SLAMCAST_HD Outcome upsert(uint64_t key, uint64_t hv, MakeValue&& make_value) {
    if constexpr (M != UpsertMode::kInsertOrAssign) {
      const Outcome o = locate(key, hv);
      if (M == UpsertMode::kInsert && o.status == Status::kFound) return {Status::kPresent, o.slot};
      if (M == UpsertMode::kAssign && o.status == Status::kNotFound) return {Status::kNotFound};
    }
    const uint64_t h = home(hv);
    lock(h);
    for (;;) {
      // Under the bucket lock no other thread fills or appends to this chain.
      int64_t found = -1, free_entry = -1;
      uint64_t e = h, last = h;
      for (;;) {
        const uint32_t f = atomics::load<atomics::Order::kAcquire>(flags_of(e));
        if (f & entry_flags::kOccupied) {
          if (atomics::load(key_of(e)) == key) {
            found = static_cast<int64_t>(e);
            break;
          }
        } else if (free_entry < 0) {
          free_entry = static_cast<int64_t>(e);
        }
        last = e;
        const uint32_t n = atomics::load<atomics::Order::kAcquire>(next_of(e));
        if (n == 0) break;
        e = n;
      }
      if (found >= 0) {
        if constexpr (M == UpsertMode::kInsert) {
          unlock(h);
          return {Status::kPresent, found};
        } else {
          const uint64_t t = static_cast<uint64_t>(found);
          if (t != h) lock(t);
          const bool still = (atomics::load(flags_of(t)) & entry_flags::kOccupied) && atomics::load(key_of(t)) == key;
          if (still) store_value<atomics::Order::kRelease>(values + t, make_value());
          if (t != h) unlock(t);
          if (!still) continue;  // removed meanwhile: scan again
          unlock(h);
          return {Status::kAssigned, found};
        }
      }
      if constexpr (M == UpsertMode::kAssign) {
        unlock(h);
        return {Status::kNotFound};
      } else {
        if (free_entry >= 0) {
          const uint64_t t = static_cast<uint64_t>(free_entry);
          if (t != h) lock(t);
          atomics::store<atomics::Order::kRelease>(key_of(t), key);
          store_value<atomics::Order::kRelease>(values + t, make_value());
          const uint32_t f = atomics::load(flags_of(t));
          // Publishes the occupant; for t != h this store also unlocks t.
          atomics::store<atomics::Order::kRelease>(flags_of(t), entry_flags::next_state(f, true) & ~(t != h ? entry_flags::kLock : 0u));
          unlock(h);
          return {Status::kInserted, free_entry};
        }
        const uint64_t taken = atomics::fetch_add(stack_taken, uint64_t{1});
        if (taken >= excess_count) {
          unlock(h);
          return {Status::kFull};
        }
        // A fresh entry nobody can reach yet: fill it, then link it to the tail.
        const uint64_t t = bucket_count() + taken;
        atomics::store(key_of(t), key);
        store_value(values + t, make_value());
        atomics::store(flags_of(t), entry_flags::kVersionOne | entry_flags::kOccupied);
        if (last != h) lock(last);
        atomics::store<atomics::Order::kRelease>(next_of(last), static_cast<uint32_t>(t));
        if (last != h) unlock(last);
        unlock(h);
        return {Status::kInserted, static_cast<int64_t>(t)};
      }
    }
  }

  SLAMCAST_HD Outcome erase(uint64_t key, uint64_t hv) {
    const Outcome o = locate(key, hv);
    if (o.status != Status::kFound) return {Status::kNotFound};
    const uint64_t e = static_cast<uint64_t>(o.slot);
    lock(e);
    const uint32_t f = atomics::load(flags_of(e));
    if ((f & entry_flags::kOccupied) && atomics::load(key_of(e)) == key) {
      // Clears the occupied flag and the lock; the link stays.
      atomics::store<atomics::Order::kRelease>(flags_of(e), entry_flags::next_state(f, false) & ~entry_flags::kLock);
      return {Status::kErased, o.slot};
    }
    unlock(e);
    return {Status::kNotFound};
  }

  SLAMCAST_HD bool extract_slot(uint64_t e, uint64_t& key, V& value) {
    if ((atomics::load(flags_of(e)) & entry_flags::kOccupied) == 0) return false;
    lock(e);
    const uint32_t f = atomics::load(flags_of(e));
    if ((f & entry_flags::kOccupied) == 0) {
      unlock(e);
      return false;
    }
    key = atomics::load(key_of(e));
    value = load_value(values + e);
    atomics::store<atomics::Order::kRelease>(flags_of(e), entry_flags::next_state(f, false) & ~entry_flags::kLock);
    return true;
  }

  // Rehash: the full insertion (appends to one chain must still be serialized).
  SLAMCAST_HD bool insert_unique(uint64_t key, uint64_t hv, V value) {
    return upsert<UpsertMode::kInsert>(key, hv, [&] { return value; }).status == Status::kInserted;
  }

  SLAMCAST_HD void lock(uint64_t e) {
    for (uint32_t round = 0;; ++round) {
      const uint32_t old = atomics::fetch_or<atomics::Order::kAcquire>(flags_of(e), entry_flags::kLock);
      if ((old & entry_flags::kLock) == 0) return;
      atomics::backoff(round);
      while (atomics::load(flags_of(e)) & entry_flags::kLock) atomics::backoff(round);
    }
  }
  SLAMCAST_HD void unlock(uint64_t e) { atomics::fetch_and<atomics::Order::kRelease>(flags_of(e), ~entry_flags::kLock); }
};

}  // namespace slamcast::hashing::detail
