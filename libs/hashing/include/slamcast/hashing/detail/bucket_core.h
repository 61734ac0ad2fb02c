#pragma once
// The default layout (Layout::kBuckets): one algorithm for host threads and CUDA
// threads over a trivially copyable view of the storage. libs/hashing/README.md
// gives the argument why no operation is lost and no key is stored twice.
//
// Storage: buckets of four 64-bit key slots (32 bytes, one GPU sector; half a
// CPU cache line) and one 64-bit control word per bucket. A key's home bucket is
// the low bits of its hash; when the home bucket has no room the key goes to the
// first slot with room along the quadratic probe sequence home + i(i+1)/2.
// A slot never becomes kEmpty again until clear() or a rebuild, and a stored
// key never moves. Two insertion modes (Insertion in types.h), fixed per table:
//  * kLockFree: slots go kEmpty -> key -> kErased, and stay kErased until the
//    next rebuild. An insertion claims the *first empty* slot along the key's
//    probe sequence by compare-and-swap; no lock.
//  * kLocked: slots go kEmpty -> key -> kErased -> key -> ...; insertions of the
//    keys of one home bucket hold its lock and reuse erased slots.
//
// Control word of bucket h (about keys whose home is h):
//   bits  0-31  filter: bit (hash >> 59) of every key of h stored outside h
//   bits 32-38  probe bound: the largest probe index of a displaced key of h
//   bits 39-62  count of keys of h stored outside h (displaced), plus the
//               insertions that announced one and have not placed it yet.
//               kLockFree: all 24 bits (every GPU thread in flight may be
//               inserting the same displaced key). kLocked: bits 39-50 (the
//               lock admits one announcing insertion) and bits 51-62 a
//               version, bumped by every removal of a map key of h
//   bit  63     lock: kLocked: serializes insertions of keys of h and, in maps,
//               removals; kLockFree maps: serializes value updates with
//               extraction (sets never take it)
// Filter and probe bound are cleared when the count drops to zero.

#include "slamcast/hashing/detail/common.h"

namespace slamcast::hashing::detail {

namespace ctrl {
inline constexpr uint64_t kFilterMask = 0xFFFFFFFFull;
inline constexpr int kProbeShift = 32;
inline constexpr uint64_t kProbeMask = uint64_t{0x7F} << kProbeShift;
inline constexpr int kCountShift = 39;
inline constexpr uint64_t kCountOne = uint64_t{1} << kCountShift;
inline constexpr uint64_t kWideCountMask = uint64_t{0xFFFFFF} << kCountShift;  // kLockFree
inline constexpr uint64_t kCountMask = uint64_t{0xFFF} << kCountShift;         // kLocked
inline constexpr int kVersionShift = 51;
inline constexpr uint64_t kVersionMask = uint64_t{0xFFF} << kVersionShift;
inline constexpr uint64_t kLock = uint64_t{1} << 63;

// The count of a kLockFree (wide) or kLocked control word.
SLAMCAST_HD constexpr uint32_t count(uint64_t c, bool wide) {
  return static_cast<uint32_t>((c & (wide ? kWideCountMask : kCountMask)) >> kCountShift);
}
SLAMCAST_HD constexpr uint32_t probe_bound(uint64_t c) { return static_cast<uint32_t>((c & kProbeMask) >> kProbeShift); }
SLAMCAST_HD constexpr uint32_t version(uint64_t c) { return static_cast<uint32_t>((c & kVersionMask) >> kVersionShift); }
SLAMCAST_HD constexpr uint64_t with_probe_bound(uint64_t c, uint32_t bound) {
  return (c & ~kProbeMask) | (static_cast<uint64_t>(bound) << kProbeShift);
}
SLAMCAST_HD constexpr uint64_t with_next_version(uint64_t c) {
  return (c & ~kVersionMask) | ((static_cast<uint64_t>(version(c) + 1) << kVersionShift) & kVersionMask);
}
}  // namespace ctrl

// How an upsert treats a key that is already stored (maps) or absent.
enum class UpsertMode : uint8_t {
  kInsert,          // absent: store; present: leave the value (kPresent)
  kInsertOrAssign,  // absent: store; present: replace the value (kAssigned)
  kAssign,          // absent: kNotFound; present: replace the value (kAssigned)
};

template <class V>
struct BucketCore {
  static constexpr Layout kLayout = Layout::kBuckets;
  static constexpr uint32_t kSlots = 4;
  static constexpr uint32_t kMaxProbe = 127;  // fits the 7-bit probe bound
  static constexpr bool kMap = kHasValues<V>;

  uint64_t* keys = nullptr;  // kSlots per bucket, 32-byte aligned
  uint64_t* ctrl = nullptr;  // one per bucket
  V* values = nullptr;       // kSlots per bucket (maps only)
  uint64_t mask = 0;         // bucket count - 1 (a power of two minus one)
  uint32_t max_probe = 0;    // min(kMaxProbe, bucket count - 1)
  Insertion insertion = Insertion::kLockFree;

  struct Bucket {
    uint64_t k[kSlots];
  };

  SLAMCAST_HD bool lock_free() const { return insertion == Insertion::kLockFree; }
  SLAMCAST_HD uint64_t bucket_count() const { return mask + 1; }
  SLAMCAST_HD uint64_t slot_count() const { return (mask + 1) * kSlots; }
  SLAMCAST_HD uint64_t home(uint64_t hv) const { return hv & mask; }
  // Triangular numbers modulo a power of two visit every bucket once.
  SLAMCAST_HD uint64_t probe(uint64_t home_bucket, uint32_t i) const {
    return (home_bucket + ((static_cast<uint64_t>(i) * (i + 1)) >> 1)) & mask;
  }
  SLAMCAST_HD static uint64_t filter_bit(uint64_t hv) { return uint64_t{1} << (hv >> 59); }

  // kUnchanging: plain loads, for a table that no thread changes meanwhile
  // (atomics::load_unchanging); otherwise GPU-scope atomic loads.
  template <bool kUnchanging = false>
  SLAMCAST_HD SLAMCAST_FORCEINLINE Bucket load_bucket(uint64_t b) const {
    Bucket bk;
    if constexpr (kUnchanging) {
      atomics::load_pair_unchanging(keys + b * kSlots, bk.k[0], bk.k[1]);
      atomics::load_pair_unchanging(keys + b * kSlots + 2, bk.k[2], bk.k[3]);
    } else {
      atomics::load_pair(keys + b * kSlots, bk.k[0], bk.k[1]);
      atomics::load_pair(keys + b * kSlots + 2, bk.k[2], bk.k[3]);
    }
    return bk;
  }
  template <bool kUnchanging = false>
  SLAMCAST_HD SLAMCAST_FORCEINLINE uint64_t load_ctrl(uint64_t h) const {
    if constexpr (kUnchanging) {
      return atomics::load_unchanging(ctrl + h);
    } else {
      // Relaxed: a key whose insertion happened before this lookup was
      // registered before it was stored, so this read sees the registration.
      return atomics::load(ctrl + h);
    }
  }
  // Bit s set where slot s holds `v`.
  SLAMCAST_HD SLAMCAST_FORCEINLINE static uint32_t slot_mask(const Bucket& bk, uint64_t v) {
    uint32_t m = 0;
SLAMCAST_UNROLL
    for (uint32_t s = 0; s < kSlots; ++s) m |= static_cast<uint32_t>(bk.k[s] == v) << s;
    return m;
  }
  SLAMCAST_HD SLAMCAST_FORCEINLINE static int match(const Bucket& bk, uint64_t key) {
    const uint32_t m = slot_mask(bk, key);
    return m ? lowest_bit(m) : -1;
  }
  // Whether any slot holds `v` (short-circuit compares: cheaper than the mask
  // where the answer is mostly no).
  SLAMCAST_HD SLAMCAST_FORCEINLINE static bool holds(const Bucket& bk, uint64_t v) {
    static_assert(kSlots == 4);
    return bk.k[0] == v || bk.k[1] == v || bk.k[2] == v || bk.k[3] == v;
  }
  SLAMCAST_HD SLAMCAST_FORCEINLINE static bool has_empty(const Bucket& bk) { return holds(bk, kEmptyKey); }

  // Where `key` is stored (kFound, slot) or kNotFound. Lock-free. A key stored
  // outside its home bucket is only looked for when the home bucket is full,
  // the control word counts displaced keys and the filter has the key's bit;
  // the search stops at the probe bound or at a bucket with an empty slot
  // (nothing was ever placed beyond one).
  template <bool kUnchanging = false>
  SLAMCAST_HD Outcome locate(uint64_t key, uint64_t hv) const {
    const uint64_t h = home(hv);
    const Bucket bk = load_bucket<kUnchanging>(h);
    const int s = match(bk, key);
    if (s >= 0) return {Status::kFound, static_cast<int64_t>(h * kSlots + s)};
    if (has_empty(bk)) return {Status::kNotFound};
    return locate_displaced<kUnchanging>(key, hv, h, load_ctrl<kUnchanging>(h));
  }

  template <bool kUnchanging = false>
  SLAMCAST_HD Outcome locate_displaced(uint64_t key, uint64_t hv, uint64_t h, uint64_t c) const {
    if (ctrl::count(c, lock_free()) == 0 || (c & filter_bit(hv)) == 0) return {Status::kNotFound};
    const uint32_t bound = ctrl::probe_bound(c);
    for (uint32_t i = 1; i <= bound; ++i) {
      const uint64_t b = probe(h, i);
      const Bucket bk = load_bucket<kUnchanging>(b);
      const int s = match(bk, key);
      if (s >= 0) return {Status::kFound, static_cast<int64_t>(b * kSlots + s)};
      if (has_empty(bk)) break;
    }
    return {Status::kNotFound};
  }

  // find() for a table that no thread changes meanwhile: the same search with
  // plain loads, and no re-reads, since no slot can change under it.
  SLAMCAST_HD Status find_unchanging(uint64_t key, uint64_t hv, V* value) const {
    const Outcome o = locate<true>(key, hv);
    if constexpr (kMap) {
      if (o.status == Status::kFound) *value = atomics::load_unchanging(values + o.slot);
    }
    return o.status;
  }

  // kFound with the value, or kNotFound.
  SLAMCAST_HD Status find(uint64_t key, uint64_t hv, V* value) const {
    if constexpr (!kMap) {
      return locate(key, hv).status;
    } else {
      if (lock_free()) {
        // A slot never holds another key after `key`, so its value is key's.
        // The acquire re-read pairs with the release that published the key
        // after its value.
        const Outcome o = locate(key, hv);
        if (o.status != Status::kFound) return o.status;
        if (atomics::load<atomics::Order::kAcquire>(keys + o.slot) != key) return Status::kNotFound;  // just removed
        *value = load_value(values + o.slot);
        return Status::kFound;
      }
      // kLocked: the value is re-read until no removal of a key of this home
      // bucket overlapped the read, so it belongs to `key` even when the slot
      // was recycled meanwhile.
      const uint64_t h = home(hv);
      for (;;) {
        const uint64_t before = atomics::load<atomics::Order::kAcquire>(ctrl + h);
        const Outcome o = locate(key, hv);
        if (o.status != Status::kFound) return o.status;
        if (atomics::load<atomics::Order::kAcquire>(keys + o.slot) != key) continue;
        // Acquire: the version check below must not be read before the value.
        const V v = load_value<atomics::Order::kAcquire>(values + o.slot);
        const uint64_t after = atomics::load<atomics::Order::kAcquire>(ctrl + h);
        if (ctrl::version(before) == ctrl::version(after)) {
          *value = v;
          return Status::kFound;
        }
      }
    }
  }

  // Insert / insert-or-assign / assign. make_value() is called at most once,
  // when the value is to be written.
  template <UpsertMode M, class MakeValue>
  SLAMCAST_HD Outcome upsert(uint64_t key, uint64_t hv, MakeValue&& make_value) {
    if (lock_free()) return upsert_lock_free<M>(key, hv, make_value);
    return upsert_locked<M>(key, hv, make_value);
  }

  // Removes `key`. kLockFree, and sets in both modes: one compare-and-swap
  // decides which of several removers wins. kLocked maps: under the home lock,
  // so that value updates (also under it) never write into a recycled slot.
  SLAMCAST_HD Outcome erase(uint64_t key, uint64_t hv) {
    const uint64_t h = home(hv);
    if (!kMap || lock_free()) {
      const Outcome o = locate(key, hv);
      if (o.status != Status::kFound) return {Status::kNotFound};
      if (!remove(h, static_cast<uint64_t>(o.slot), key)) return {Status::kNotFound};
      return {Status::kErased, o.slot};
    }
    if (locate(key, hv).status != Status::kFound) return {Status::kNotFound};
    lock(h);
    const Outcome o = locate(key, hv);
    if (o.status != Status::kFound) {
      unlock(h);
      return {Status::kNotFound};
    }
    remove_locked(h, static_cast<uint64_t>(o.slot));
    return {Status::kErased, o.slot};
  }

  // Removes whatever key `slot` holds; false when it holds none or another
  // thread removed it first. Used by extraction.
  SLAMCAST_HD bool extract_slot(uint64_t slot, uint64_t& key, V& value) {
    const uint64_t k = atomics::load(keys + slot);
    if (!is_valid_key(k)) return false;
    const uint64_t h = home(hash_key(k));
    if constexpr (!kMap) {
      if (!remove(h, slot, k)) return false;
      key = k;
      return true;
    } else {
      // Under the home lock, which value updates also hold: the value taken out
      // is the key's last one.
      lock(h);
      if (atomics::load<atomics::Order::kAcquire>(keys + slot) != k) {
        unlock(h);
        return false;
      }
      value = load_value(values + slot);
      if (!lock_free()) {
        remove_locked(h, slot);
      } else {
        const bool won = remove(h, slot, k);  // a lock-free erase may win instead
        unlock(h);
        if (!won) return false;
      }
      key = k;
      return true;
    }
  }

  // Stores a key known to be absent, with no lock (rehash: keys are unique and
  // nothing else runs). False when no slot is free within reach.
  SLAMCAST_HD bool insert_unique(uint64_t key, uint64_t hv, V value) {
    const uint64_t h = home(hv);
    uint32_t registered = 0;  // probe index the control word covers (0: none)
    for (uint32_t i = 0; i <= max_probe; ++i) {
      const uint64_t b = probe(h, i);
      const Bucket bk = load_bucket(b);
SLAMCAST_UNROLL
      for (uint32_t s = 0; s < kSlots; ++s) {
        if (!is_free_slot(bk.k[s])) continue;
        if (i > registered) {
          register_displaced(h, i, filter_bit(hv), registered == 0);
          registered = i;
        }
        uint64_t expected = bk.k[s];
        if (atomics::cas<atomics::Order::kRelaxed>(keys + b * kSlots + s, expected, key)) {
          store_value(values + b * kSlots + s, value);
          return true;
        }
      }
    }
    if (registered) release_displaced(h);
    return false;
  }

  // --- internals -----------------------------------------------------------

  // kLockFree insertion. Walks the probe sequence bucket by bucket: `key` seen
  // -> present; otherwise claims the first empty slot by compare-and-swap, and
  // on a lost race looks at what the winner stored. Every slot passed over held
  // a key, kErased or (maps) a published key when read, so it never becomes
  // empty again: two inserters of one key agree on the first empty slot, the
  // loser sees the key there, and lookups never stop in front of it.
  template <UpsertMode M, class MakeValue>
  SLAMCAST_HD Outcome upsert_lock_free(uint64_t key, uint64_t hv, MakeValue& make_value) {
    if constexpr (M == UpsertMode::kAssign) {
      return assign_locked_value(key, hv, make_value);
    } else {
      for (;;) {
        const Outcome o = claim_first_empty(key, hv, make_value);
        if (M == UpsertMode::kInsert || o.status != Status::kPresent) return o;
        const Outcome assigned = assign_locked_value(key, hv, make_value);
        if (assigned.status == Status::kAssigned) return assigned;
        // Removed before its value could be replaced: insert again.
      }
    }
  }

  // kInserted, kPresent (where) or kFull.
  template <class MakeValue>
  SLAMCAST_HD Outcome claim_first_empty(uint64_t key, uint64_t hv, MakeValue& make_value) {
    const uint64_t h = home(hv);
    uint32_t registered = 0;  // probe index the control word covers (0: none)
    int64_t present = -1;
    for (uint32_t i = 0; i <= max_probe && present < 0; ++i) {
      const uint64_t b = probe(h, i);
      uint64_t* const slots = keys + b * kSlots;
      Bucket bk = load_bucket(b);
      if constexpr (kMap) {
        // An insertion between claim and publication may be of `key`: wait for
        // it (a slot is reserved at most once between rebuilds).
        for (uint32_t round = 0; slot_mask(bk, kReservedKey) != 0; ++round) {
          atomics::backoff(round);
          bk = load_bucket(b);
        }
      }
      // A full bucket without the key (most of a long probe) costs one compare per slot and value.
      if (holds(bk, key)) {
        present = static_cast<int64_t>(b * kSlots + match(bk, key));
        break;
      }
      if (!holds(bk, kEmptyKey)) continue;
      // Empty slots in slot order; the others hold a key or kErased for good.
      for (uint32_t empty = slot_mask(bk, kEmptyKey); empty != 0; empty &= empty - 1) {
        const int s = lowest_bit(empty);
        if (i > registered) {
          // Announced before the key can be seen (count, filter, bound).
          register_displaced(h, i, filter_bit(hv), registered == 0);
          registered = i;
        }
        uint64_t seen = kEmptyKey;
        if (claim(slots + s, seen, key, i > 0, make_value)) return {Status::kInserted, static_cast<int64_t>(b * kSlots + s)};
        // Lost the slot: `seen` holds what the winner stored.
        if constexpr (kMap) {
          for (uint32_t round = 0; seen == kReservedKey; ++round) {
            atomics::backoff(round);
            seen = atomics::load(slots + s);
          }
        }
        if (seen == key) {
          present = static_cast<int64_t>(b * kSlots + s);
          break;
        }
      }
    }
    if (registered) release_displaced(h);  // registered but not stored here
    return present >= 0 ? Outcome{Status::kPresent, present} : Outcome{Status::kFull};
  }

  // Claims the empty slot p (expected == kEmptyKey) for `key`; on failure
  // `expected` receives the slot's content. A displaced key is published with
  // release so that its control-word registration is seen first.
  template <class MakeValue>
  SLAMCAST_HD SLAMCAST_FORCEINLINE bool claim(uint64_t* p, uint64_t& expected, uint64_t key, bool displaced,
                                              MakeValue& make_value) {
    if constexpr (kMap) {
      // Reserve, write the value, then publish the key.
      if (!atomics::cas<atomics::Order::kRelaxed>(p, expected, kReservedKey)) return false;
      store_value(values + (p - keys), make_value());
      atomics::store<atomics::Order::kRelease>(p, key);
      return true;
    } else {
      if (displaced) return atomics::cas<atomics::Order::kRelease>(p, expected, key);
      return atomics::cas<atomics::Order::kRelaxed>(p, expected, key);
    }
  }

  // kLockFree maps: replaces the value of a stored key under the home lock
  // (which extraction holds while it takes a value out). kAssigned or kNotFound.
  template <class MakeValue>
  SLAMCAST_HD Outcome assign_locked_value(uint64_t key, uint64_t hv, MakeValue& make_value) {
    const Outcome found = locate(key, hv);
    if (found.status != Status::kFound) return {Status::kNotFound};
    if constexpr (!kMap) return {Status::kAssigned, found.slot};  // no value to replace
    const uint64_t h = home(hv);
    lock(h);
    const Outcome o = locate(key, hv);
    if (o.status == Status::kFound) store_value<atomics::Order::kRelease>(values + o.slot, make_value());
    unlock(h);
    return o.status == Status::kFound ? Outcome{Status::kAssigned, o.slot} : Outcome{Status::kNotFound};
  }

  // Lock-free removal of `key` from `slot`: one compare-and-swap to kErased;
  // false when another remover won. A displaced key's count drops after the
  // key is gone (release), so a lookup that trusts the count is right, and
  // after the inserter's announcement (acquire, pairing with the release that
  // published the key), so the count never drops below the keys it covers.
  SLAMCAST_HD bool remove(uint64_t h, uint64_t slot, uint64_t key) {
    uint64_t expected = key;
    if (slot / kSlots == h) return atomics::cas<atomics::Order::kRelaxed>(keys + slot, expected, kErasedKey);
    if (!atomics::cas<atomics::Order::kAcquire>(keys + slot, expected, kErasedKey)) return false;
    release_displaced(h);
    return true;
  }

  // kLocked insertion: a lock-free pre-check, then under the home lock a
  // lookup and place().
  template <UpsertMode M, class MakeValue>
  SLAMCAST_HD Outcome upsert_locked(uint64_t key, uint64_t hv, MakeValue& make_value) {
    // Lock-free pre-check: a key that is already there needs no lock.
    if constexpr (M != UpsertMode::kInsertOrAssign) {
      const Outcome o = locate(key, hv);
      if (M == UpsertMode::kInsert && o.status == Status::kFound) return {Status::kPresent, o.slot};
      if (M == UpsertMode::kAssign && o.status == Status::kNotFound) return {Status::kNotFound};
    }
    const uint64_t h = home(hv);
    lock(h);
    // Under the lock no other thread inserts a key of h: whatever we find now
    // stays true until we unlock, except that removals may take keys away.
    const Outcome o = locate(key, hv);
    if (o.status == Status::kFound) {
      if constexpr (M == UpsertMode::kInsert) {
        unlock(h);
        return {Status::kPresent, o.slot};
      } else {
        store_value<atomics::Order::kRelease>(values + o.slot, make_value());
        unlock(h);
        return {Status::kAssigned, o.slot};
      }
    }
    if constexpr (M == UpsertMode::kAssign) {
      unlock(h);
      return {Status::kNotFound};
    } else {
      const Outcome placed = place(key, hv, h, make_value);
      unlock(h);
      return placed;
    }
  }

  SLAMCAST_HD void lock(uint64_t h) {
    for (uint32_t round = 0;; ++round) {
      const uint64_t old = atomics::fetch_or<atomics::Order::kAcquire>(ctrl + h, ctrl::kLock);
      if ((old & ctrl::kLock) == 0) return;
      atomics::backoff(round);
      // Wait for a release before trying again: fewer atomics on a hot word.
      while (atomics::load(ctrl + h) & ctrl::kLock) atomics::backoff(round);
    }
  }
  SLAMCAST_HD void unlock(uint64_t h) { atomics::fetch_and<atomics::Order::kRelease>(ctrl + h, ~ctrl::kLock); }

  // Announces (before the key becomes visible) a key of h about to be stored at
  // probe index `dist`: count + 1 (only the first time), filter bit, probe bound.
  // Relaxed: the key is published afterwards with release. No retry loop over
  // the whole word: thousands of GPU threads may announce the same key at once,
  // and only the bound needs a compare-and-swap, which stops as soon as any
  // thread has raised it far enough.
  SLAMCAST_HD void register_displaced(uint64_t h, uint32_t dist, uint64_t bit, bool first) {
    uint64_t c = first ? atomics::fetch_add(ctrl + h, ctrl::kCountOne) + ctrl::kCountOne : atomics::load(ctrl + h);
    if ((c & bit) == 0) c = atomics::fetch_or(ctrl + h, bit) | bit;
    while (ctrl::probe_bound(c) < dist) {
      if (atomics::cas<atomics::Order::kRelaxed>(ctrl + h, c, ctrl::with_probe_bound(c, dist))) return;
    }
  }

  // A displaced key of h is gone (or was never stored): count - 1, ordered
  // after the removal; the last one clears filter and bound.
  SLAMCAST_HD void release_displaced(uint64_t h) {
    const uint64_t c =
        atomics::fetch_add<atomics::Order::kRelease>(ctrl + h, ~ctrl::kCountOne + 1) - ctrl::kCountOne;
    if (ctrl::count(c, lock_free()) == 0 && (c & (ctrl::kFilterMask | ctrl::kProbeMask)) != 0) {
      uint64_t expected = c;
      atomics::cas<atomics::Order::kRelaxed>(ctrl + h, expected, c & ~(ctrl::kFilterMask | ctrl::kProbeMask));
    }
  }

  // kLocked maps, home lock held: bump the version first (so a reader that saw
  // the old version re-reads), then free the slot, then drop the count and the lock.
  SLAMCAST_HD void remove_locked(uint64_t h, uint64_t slot) {
    uint64_t c = atomics::load(ctrl + h);
    while (!atomics::cas(ctrl + h, c, ctrl::with_next_version(c))) {
    }
    atomics::store<atomics::Order::kRelease>(keys + slot, kErasedKey);
    const bool displaced = slot / kSlots != h;
    c = atomics::load(ctrl + h);
    for (;;) {
      uint64_t n = c & ~ctrl::kLock;
      if (displaced) {
        n -= ctrl::kCountOne;
        if (ctrl::count(n, false) == 0) n &= ~(ctrl::kFilterMask | ctrl::kProbeMask);
      }
      if (atomics::cas<atomics::Order::kRelease>(ctrl + h, c, n)) return;
    }
  }

  // kLocked, home lock held and `key` absent: claims the first free (empty or
  // erased) slot along the probe sequence. Every slot passed over was seen
  // holding a key, so it can never be empty again and lookups walk past it to
  // the new key.
  template <class MakeValue>
  SLAMCAST_HD Outcome place(uint64_t key, uint64_t hv, uint64_t h, MakeValue& make_value) {
    uint32_t registered = 0;
    for (uint32_t i = 0; i <= max_probe; ++i) {
      const uint64_t b = probe(h, i);
      const Bucket bk = load_bucket(b);
SLAMCAST_UNROLL
      for (uint32_t s = 0; s < kSlots; ++s) {
        if (!is_free_slot(bk.k[s])) continue;
        if (i > registered) {
          register_displaced(h, i, filter_bit(hv), registered == 0);
          registered = i;
        }
        const uint64_t slot = b * kSlots + s;
        uint64_t expected = bk.k[s];
        if constexpr (kMap) {
          // Claim, write the value, then publish the key.
          if (atomics::cas(keys + slot, expected, kReservedKey)) {
            store_value<atomics::Order::kRelease>(values + slot, make_value());
            atomics::store<atomics::Order::kRelease>(keys + slot, key);
            return {Status::kInserted, static_cast<int64_t>(slot)};
          }
        } else {
          if (atomics::cas(keys + slot, expected, key)) return {Status::kInserted, static_cast<int64_t>(slot)};
        }
      }
    }
    if (registered) release_displaced(h);
    return {Status::kFull};
  }
};

}  // namespace slamcast::hashing::detail
