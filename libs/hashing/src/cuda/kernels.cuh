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

// Counts the calling threads' kFull results (one atomic per converged group).
__device__ SLAMCAST_FORCEINLINE void count_full(uint64_t* full, Status s) {
  add_to_size(full, s == Status::kFull ? 1 : 0);
}

template <class Core, class V, UpsertMode M>
__global__ void __launch_bounds__(kBlock) upsert(Core core, const uint64_t* __restrict__ keys,
                                                 const V* __restrict__ values, size_t n, Status* __restrict__ status,
                                                 uint64_t* size, uint64_t* full) {
  const size_t i = static_cast<size_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const uint64_t key = keys[i];
  Status s = Status::kInvalidKey;
  if (is_valid_key(key)) {
    const V value = values ? values[i] : V{};
    s = core.template upsert<M>(key, hash_key(key), [value] { return value; }).status;
  }
  status[i] = s;
  add_to_size(size, size_delta(s));
  if (full) count_full(full, s);
}

template <class Core>
__global__ void __launch_bounds__(kBlock) erase(Core core, const uint64_t* __restrict__ keys, size_t n,
                                                Status* __restrict__ status, uint64_t* size) {
  const size_t i = static_cast<size_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const uint64_t key = keys[i];
  const Status s = is_valid_key(key) ? core.erase(key, hash_key(key)).status : Status::kInvalidKey;
  status[i] = s;
  add_to_size(size, size_delta(s));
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
                                                uint64_t* size, uint64_t* full) {
  const size_t i = static_cast<size_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const uint64_t key = keys[i];
  Status s = Status::kInvalidKey;
  if (is_valid_key(key)) {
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
  status[i] = s;
  add_to_size(size, size_delta(s));
  count_full(full, s);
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
// counters[0]: tickets taken, counters[1]: holes.
template <class Core, class V>
__global__ void __launch_bounds__(kBlock) extract(Core core, uint64_t start, uint64_t window, uint64_t positions,
                                                  uint64_t need, uint64_t* __restrict__ out_keys,
                                                  V* __restrict__ out_values, uint64_t* counters, uint64_t* size) {
  const uint64_t i = static_cast<uint64_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  uint64_t pos = start + i;
  if (pos >= positions) pos -= positions;
  // Every thread of the warp reaches the ballot.
  const bool candidate = i < window && atomics::load(counters) < need && holds_key(core, pos);
  const unsigned mask = __ballot_sync(0xFFFFFFFFu, candidate);
  if (!candidate) return;
  const unsigned lane = threadIdx.x & 31u;
  const unsigned leader = __ffs(mask) - 1;
  uint64_t base = 0;
  if (lane == leader) base = atomics::fetch_add(counters, static_cast<uint64_t>(__popc(mask)));
  base = __shfl_sync(mask, base, leader);
  const uint64_t t = base + __popc(mask & ((1u << lane) - 1u));
  if (t >= need) return;
  uint64_t k;
  V v{};
  if (core.extract_slot(pos, k, v)) {
    out_keys[t] = k;
    if constexpr (kHasValues<V>) {
      if (out_values) out_values[t] = v;
    }
    add_to_size(size, -1);
  } else {
    out_keys[t] = kEmptyKey;
    atomics::fetch_add(counters + 1, uint64_t{1});
  }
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

// Rebuild: every key of `from` into `to` (nothing else runs).
template <class Core, class V>
__global__ void __launch_bounds__(kBlock) rebuild(Core from, Core to, uint64_t* moved, uint64_t* failed) {
  const uint64_t pos = static_cast<uint64_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (pos >= from.slot_count()) return;
  uint64_t k;
  V v{};
  if (!Geometry<Core>::read_quiescent(from, pos, k, v)) return;
  if (to.insert_unique(k, hash_key(k), v)) {
    add_to_size(moved, 1);
  } else {
    atomics::store(failed, uint64_t{1});
  }
}

}  // namespace slamcast::hashing::detail::kernels
