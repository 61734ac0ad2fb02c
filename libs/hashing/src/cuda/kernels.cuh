#pragma once
// Kernels of the CUDA backend: one thread per key (bulk calls) or per slot
// (extraction, rebuild), all running the shared algorithm of the cores.

#include <cuda_runtime.h>

#include <cstdint>

#include "slamcast/hashing/detail/bucket_core.h"
#include "slamcast/hashing/detail/paper_core.h"
#include "slamcast/hashing/view.h"
#include "storage.h"

namespace slamcast::hashing::detail::kernels {

inline constexpr unsigned kBlock = 256;

template <class Core, class V>
__device__ SLAMCAST_FORCEINLINE Status upsert_one(Core& core, UpsertMode mode, uint64_t key, V value) {
  auto make = [value] { return value; };
  const uint64_t hv = hash_key(key);
  switch (mode) {
    case UpsertMode::kInsert: return core.template upsert<UpsertMode::kInsert>(key, hv, make).status;
    case UpsertMode::kInsertOrAssign: return core.template upsert<UpsertMode::kInsertOrAssign>(key, hv, make).status;
    default: return core.template upsert<UpsertMode::kAssign>(key, hv, make).status;
  }
}

// Adds the block's changes of the table's counters (counters[kSizeCounter],
// counters[kErasedCounter]) and of a kFull count (nullptr: none): warp sums,
// block sums in shared memory, then one atomic per counter and block instead
// of one per warp (or per thread, where threads leave an operation at
// different times). Every thread of the block calls it once, at the end.
__device__ SLAMCAST_FORCEINLINE void add_block_counts(uint64_t* counters, int size_delta, int erased_delta,
                                                      uint64_t* full, int full_delta) {
  __shared__ int sums[3];
  if (threadIdx.x < 3) sums[threadIdx.x] = 0;
  __syncthreads();
  const int warp_size_delta = __reduce_add_sync(0xFFFFFFFFu, size_delta);
  const int warp_erased = __reduce_add_sync(0xFFFFFFFFu, erased_delta);
  const int warp_full = __reduce_add_sync(0xFFFFFFFFu, full_delta);
  if ((threadIdx.x & 31u) == 0) {
    if (warp_size_delta != 0) atomicAdd(&sums[0], warp_size_delta);
    if (warp_erased != 0) atomicAdd(&sums[1], warp_erased);
    if (warp_full != 0) atomicAdd(&sums[2], warp_full);
  }
  __syncthreads();
  if (threadIdx.x == 0) {
    if (sums[0] != 0) {
      atomics::fetch_add(counters + kSizeCounter, static_cast<uint64_t>(static_cast<int64_t>(sums[0])));
    }
    if (sums[1] != 0) atomics::fetch_add(counters + kErasedCounter, static_cast<uint64_t>(sums[1]));
    if (sums[2] != 0 && full) atomics::fetch_add(full, static_cast<uint64_t>(sums[2]));
  }
}

// Counts the status of the calling thread's operation (`any`: it had one).
template <class Core>
__device__ SLAMCAST_FORCEINLINE void count_block(const Core& core, uint64_t* counters, uint64_t* full, Status s,
                                                 bool any) {
  add_block_counts(counters, any ? size_delta(s) : 0, any && counts_erased(core) && s == Status::kErased ? 1 : 0,
                   full, any && s == Status::kFull ? 1 : 0);
}

// No thread leaves early: all of them reach the block's counting at the end.
template <class Core, class V, UpsertMode M>
__global__ void __launch_bounds__(kBlock) upsert(Core core, const uint64_t* __restrict__ keys,
                                                 const V* __restrict__ values, size_t n, Status* __restrict__ status,
                                                 uint64_t* counters, uint64_t* full) {
  const size_t i = static_cast<size_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  Status s = Status::kInvalidKey;
  if (i < n) {
    const uint64_t key = keys[i];
    if (is_valid_key(key)) {
      const V value = values ? values[i] : V{};
      s = core.template upsert<M>(key, hash_key(key), [value] { return value; }).status;
    }
    status[i] = s;
  }
  count_block(core, counters, full, s, i < n);
}

template <class Core>
__global__ void __launch_bounds__(kBlock) erase(Core core, const uint64_t* __restrict__ keys, size_t n,
                                                Status* __restrict__ status, uint64_t* counters) {
  const size_t i = static_cast<size_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  Status s = Status::kInvalidKey;
  if (i < n) {
    const uint64_t key = keys[i];
    if (is_valid_key(key)) s = core.erase(key, hash_key(key)).status;
    status[i] = s;
  }
  count_block(core, counters, nullptr, s, i < n);
}

template <class Core, class V>
__global__ void __launch_bounds__(kBlock) find(Core core, const uint64_t* __restrict__ keys, size_t n,
                                               Status* __restrict__ status, V* __restrict__ values) {
  const size_t i = static_cast<size_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const uint64_t key = keys[i];
  V v{};
  const Status s = is_valid_key(key) ? core.find(key, hash_key(key), &v) : Status::kInvalidKey;
  status[i] = s;
  if constexpr (kHasValues<V>) {
    if (values) values[i] = v;
  }
}

template <class Core, class V>
__global__ void __launch_bounds__(kBlock) apply(Core core, const OpKind* __restrict__ kinds,
                                                const uint64_t* __restrict__ keys, const V* __restrict__ values,
                                                size_t n, Status* __restrict__ status, V* __restrict__ found,
                                                uint64_t* counters, uint64_t* full) {
  const size_t i = static_cast<size_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  const uint64_t key = i < n ? keys[i] : kEmptyKey;
  Status s = Status::kInvalidKey;
  if (i < n && is_valid_key(key)) {
    const V value = values ? values[i] : V{};
    switch (kinds[i]) {
      case OpKind::kInsert: s = upsert_one(core, UpsertMode::kInsert, key, value); break;
      case OpKind::kInsertOrAssign:
        s = upsert_one(core, kHasValues<V> ? UpsertMode::kInsertOrAssign : UpsertMode::kInsert, key, value);
        break;
      case OpKind::kErase: s = core.erase(key, hash_key(key)).status; break;
      case OpKind::kFind: {
        V v{};
        s = core.find(key, hash_key(key), &v);
        if constexpr (kHasValues<V>) {
          if (found) found[i] = v;
        }
        break;
      }
    }
  }
  if (i < n) status[i] = s;
  count_block(core, counters, full, s, i < n);
}

// Whether a slot holds a key right now.
template <class V>
__device__ SLAMCAST_FORCEINLINE bool holds_key(const BucketCore<V>& core, uint64_t pos) {
  return is_valid_key(atomics::load(core.keys + pos));
}
template <class V>
__device__ SLAMCAST_FORCEINLINE bool holds_key(const PaperCore<V>& core, uint64_t pos) {
  return (atomics::load(core.flags_of(pos)) & entry_flags::kOccupied) != 0;
}

// One thread per position of [start, start + window) (mod positions). A thread
// that sees a key takes a ticket (warp-aggregated) and, while tickets last,
// removes the key into out[ticket]; a lost race leaves kEmptyKey (a hole).
// tickets[0]: tickets taken, tickets[1]: holes.
template <class Core, class V>
__global__ void __launch_bounds__(kBlock) extract(Core core, uint64_t start, uint64_t window, uint64_t positions,
                                                  uint64_t need, uint64_t* __restrict__ out_keys,
                                                  V* __restrict__ out_values, uint64_t* tickets, uint64_t* counters) {
  const uint64_t i = static_cast<uint64_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  uint64_t pos = start + i;
  if (pos >= positions) pos -= positions;
  // Every thread of the warp reaches the ballot, and every thread of the block the counting.
  const bool candidate = i < window && atomics::load(tickets) < need && holds_key(core, pos);
  const unsigned mask = __ballot_sync(0xFFFFFFFFu, candidate);
  bool removed = false;
  if (candidate) {
    const unsigned lane = threadIdx.x & 31u;
    const unsigned leader = __ffs(mask) - 1;
    uint64_t base = 0;
    if (lane == leader) base = atomics::fetch_add(tickets, static_cast<uint64_t>(__popc(mask)));
    base = __shfl_sync(mask, base, leader);
    const uint64_t t = base + __popc(mask & ((1u << lane) - 1u));
    if (t < need) {
      uint64_t k;
      V v{};
      removed = core.extract_slot(pos, k, v);
      if (removed) {
        out_keys[t] = k;
        if constexpr (kHasValues<V>) {
          if (out_values) out_values[t] = v;
        }
      } else {
        out_keys[t] = kEmptyKey;
        atomics::fetch_add(tickets + 1, uint64_t{1});
      }
    }
  }
  add_block_counts(counters, removed ? -1 : 0, removed && counts_erased(core) ? 1 : 0, nullptr, 0);
}

// Moves the entries of [0, n) without holes to the front of `to` (any order).
template <class V>
__global__ void __launch_bounds__(kBlock) compact(const uint64_t* __restrict__ keys, const V* __restrict__ values,
                                                  uint64_t n, uint64_t* __restrict__ to_keys,
                                                  V* __restrict__ to_values, uint64_t* count) {
  const uint64_t i = static_cast<uint64_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const uint64_t k = keys[i];
  if (k == kEmptyKey) return;
  const uint64_t t = atomics::fetch_add(count, uint64_t{1});
  to_keys[t] = k;
  if constexpr (kHasValues<V>) {
    if (values) to_values[t] = values[i];
  }
}

// Rebuild: every key of `from` into `to` (nothing else runs). counters
// receives the number moved; failed is set when a key found no room.
template <class Core, class V>
__global__ void __launch_bounds__(kBlock) rebuild(Core from, Core to, uint64_t* counters, uint64_t* failed) {
  const uint64_t pos = static_cast<uint64_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  uint64_t k;
  V v{};
  bool moved = false;
  if (pos < from.slot_count() && Geometry<Core>::read_quiescent(from, pos, k, v)) {
    moved = to.insert_unique(k, hash_key(k), v);
    if (!moved) atomics::store(failed, uint64_t{1});
  }
  add_block_counts(counters, moved ? 1 : 0, 0, nullptr, 0);
}

}  // namespace slamcast::hashing::detail::kernels
