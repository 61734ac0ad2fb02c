#pragma once
// Volume parameters, block geometry and the encoding of the block map's values,
// shared by the CPU loops and the CUDA kernels (one algorithm, two backends).
//
// Floating point: every per-element function here is compiled without
// contraction into fused multiply-adds (-ffp-contract=off on the host, -fmad=false
// in device code), so the backends compute bit-identical block sets, voxels and
// rays from the same inputs; the CPU results are the oracle of the GPU tests.

#include <cmath>
#include <cstdint>

#include "slamcast/core/block_key.h"
#include "slamcast/core/camera.h"
#include "slamcast/core/hd.h"
#include "slamcast/core/math.h"
#include "slamcast/core/voxel.h"

namespace slamcast::fusion::detail {

struct VolumeParams {
  float voxel_size = 0.005f;
  float inv_voxel_size = 200.0f;
  float block_size = 0.04f;        // kBlockSide * voxel_size
  float inv_block_size = 25.0f;
  float truncation = 0.06f;
  float inv_truncation = 1.0f / 0.06f;
  float max_weight = 128.0f;
  float min_depth = 0.1f;
  float max_depth = 4.0f;

  static VolumeParams make(float voxel_size, float truncation, float max_weight, float min_depth, float max_depth) {
    VolumeParams p;
    p.voxel_size = voxel_size;
    p.inv_voxel_size = 1.0f / voxel_size;
    p.block_size = voxel_size * static_cast<float>(kBlockSide);
    p.inv_block_size = 1.0f / p.block_size;
    p.truncation = truncation;
    p.inv_truncation = 1.0f / truncation;
    p.max_weight = max_weight;
    p.min_depth = min_depth;
    p.max_depth = max_depth;
    return p;
  }
};

// Depth outside the configured range (and NaN) is invalid: 0.
SLAMCAST_HD SLAMCAST_FORCEINLINE float depth_in_range(float d, const VolumeParams& v) {
  return d >= v.min_depth && d <= v.max_depth ? d : 0.0f;
}

// Values of the block map: a pool slot, or (top bit set) an index into host storage.
inline constexpr uint32_t kHostBit = 0x80000000u;
SLAMCAST_HD constexpr bool on_host(uint32_t value) { return (value & kHostBit) != 0; }
SLAMCAST_HD constexpr uint32_t host_value(uint32_t host_index) { return host_index | kHostBit; }
SLAMCAST_HD constexpr uint32_t host_index(uint32_t value) { return value & ~kHostBit; }
inline constexpr uint32_t kNoSlot = 0xFFFFFFFFu;

// floor for |v| < 2^31 without a library call (truncate, then correct negatives).
SLAMCAST_HD SLAMCAST_FORCEINLINE int floor_to_int(float v) {
  const int i = static_cast<int>(v);
  return i - (static_cast<float>(i) > v ? 1 : 0);
}
SLAMCAST_HD constexpr int min_int(int a, int b) { return a < b ? a : b; }
// min/max as compare-and-select: one instruction on every target (fminf is a
// library call on baseline x86-64), and identical results in both backends.
SLAMCAST_HD SLAMCAST_FORCEINLINE float min_f(float a, float b) { return a < b ? a : b; }
SLAMCAST_HD SLAMCAST_FORCEINLINE float max_f(float a, float b) { return a > b ? a : b; }
SLAMCAST_HD constexpr int max_int(int a, int b) { return a > b ? a : b; }

// Voxel (i, j, k) sits at (i, j, k) * voxel_size; block b holds voxels 8b .. 8b + 7.
SLAMCAST_HD SLAMCAST_FORCEINLINE Vec3i voxel_of_point(const Vec3f& p, float inv_voxel_size) {
  return {floor_to_int(p.x * inv_voxel_size + 0.5f), floor_to_int(p.y * inv_voxel_size + 0.5f),
          floor_to_int(p.z * inv_voxel_size + 0.5f)};
}
SLAMCAST_HD SLAMCAST_FORCEINLINE Vec3i block_of_voxel(const Vec3i& v) { return {v.x >> 3, v.y >> 3, v.z >> 3}; }
SLAMCAST_HD SLAMCAST_FORCEINLINE int local_index(const Vec3i& v) { return voxel_index(v.x & 7, v.y & 7, v.z & 7); }

SLAMCAST_HD SLAMCAST_FORCEINLINE bool block_in_range(const Vec3i& b) { return BlockKey::in_range(b.x, b.y, b.z); }

// World position of voxel 0 of a block.
SLAMCAST_HD SLAMCAST_FORCEINLINE Vec3f block_origin(const BlockCoord& b, float voxel_size) {
  return {static_cast<float>(b.x * kBlockSide) * voxel_size, static_cast<float>(b.y * kBlockSide) * voxel_size,
          static_cast<float>(b.z * kBlockSide) * voxel_size};
}

// Camera-space frame of a block: voxel (x, y, z) of it is at
// ((origin + z az) + y ay) + x ax, in this order in every backend.
struct BlockFrame {
  Vec3f origin, ax, ay, az;
};
SLAMCAST_HD SLAMCAST_FORCEINLINE BlockFrame block_frame(const BlockCoord& b, const Pose& world_to_camera,
                                                        float voxel_size) {
  const Mat3f& r = world_to_camera.rotation;
  BlockFrame f;
  f.origin = world_to_camera * block_origin(b, voxel_size);
  f.ax = Vec3f{r.m[0], r.m[3], r.m[6]} * voxel_size;
  f.ay = Vec3f{r.m[1], r.m[4], r.m[7]} * voxel_size;
  f.az = Vec3f{r.m[2], r.m[5], r.m[8]} * voxel_size;
  return f;
}
// Spelled out per component (no temporaries passed by reference), so that host
// loops over x vectorise.
SLAMCAST_HD SLAMCAST_FORCEINLINE Vec3f row_point(const BlockFrame& f, int y, int z) {
  const float fy = static_cast<float>(y), fz = static_cast<float>(z);
  return Vec3f{(f.origin.x + f.az.x * fz) + f.ay.x * fy, (f.origin.y + f.az.y * fz) + f.ay.y * fy,
               (f.origin.z + f.az.z * fz) + f.ay.z * fy};
}
SLAMCAST_HD SLAMCAST_FORCEINLINE Vec3f voxel_point(const BlockFrame& f, Vec3f row, int x) {
  const float fx = static_cast<float>(x);
  return Vec3f{row.x + f.ax.x * fx, row.y + f.ax.y * fx, row.z + f.ax.z * fx};
}

// Borrowed image planes (host or device memory).
struct DepthView {
  const float* data = nullptr;  // metres, 0 = invalid (already range-filtered)
  int width = 0;
  int height = 0;
  SLAMCAST_HD float at(int x, int y) const { return data[y * width + x]; }
};

}  // namespace slamcast::fusion::detail
