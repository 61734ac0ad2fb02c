#pragma once
// Hash functions for block keys and plain 64-bit keys.

#include <cstdint>

#include "slamcast/core/block_key.h"
#include "slamcast/core/hd.h"

namespace slamcast {

// The spatial hash of Teschner et al. used by the paper, InfiniTAM and
// VoxelHashing: (x*p1 ^ y*p2 ^ z*p3) in 32-bit unsigned arithmetic. Callers reduce
// it modulo the bucket count.
struct SpatialHash {
  SLAMCAST_HD constexpr uint32_t operator()(BlockKey k) const {
    return (static_cast<uint32_t>(k.x()) * 73856093u) ^ (static_cast<uint32_t>(k.y()) * 19349669u) ^
           (static_cast<uint32_t>(k.z()) * 83492791u);
  }
};

// A full-avalanche 64-bit mixer (the finalizer of MurmurHash3) applied to the
// packed key. Spreads spatially coherent keys evenly over power-of-two tables,
// where the spatial hash leaves its low bits correlated.
struct MixHash {
  SLAMCAST_HD constexpr uint64_t operator()(uint64_t v) const {
    v ^= v >> 33;
    v *= 0xff51afd7ed558ccdull;
    v ^= v >> 33;
    v *= 0xc4ceb9fe1a85ec53ull;
    v ^= v >> 33;
    return v;
  }
  SLAMCAST_HD constexpr uint64_t operator()(BlockKey k) const { return (*this)(k.packed()); }
};

}  // namespace slamcast
