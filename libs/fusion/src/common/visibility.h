#pragma once
// Which blocks a camera sees: the view frustum test that decides swap-out, and
// the per-tile depth range of projected blocks that bounds raycasting.

#include "common/volume.h"

namespace slamcast::fusion::detail {

// The pyramid of pixel rays through the image, between near and far (camera z),
// as four side planes through the camera centre with inward unit normals.
struct ViewFrustum {
  Pose world_to_camera;
  Vec3f side[4];
  float near_z = 0.0f;
  float far_z = 0.0f;

  static ViewFrustum make(const Pose& camera_to_world, const Intrinsics& k, float near_z, float far_z) {
    ViewFrustum f;
    f.world_to_camera = camera_to_world.inverse();
    // u = fx x / z + cx lies in [-0.5, width - 0.5] <=> fx x + (cx + 0.5) z >= 0 and
    // (width - 0.5 - cx) z - fx x >= 0 (z > 0); likewise for v. The sign of fx, fy
    // does not matter: only z > 0 was multiplied.
    const float w = static_cast<float>(k.width) - 0.5f;
    const float h = static_cast<float>(k.height) - 0.5f;
    f.side[0] = normalized(Vec3f{k.fx, 0.0f, k.cx + 0.5f});
    f.side[1] = normalized(Vec3f{-k.fx, 0.0f, w - k.cx});
    f.side[2] = normalized(Vec3f{0.0f, k.fy, k.cy + 0.5f});
    f.side[3] = normalized(Vec3f{0.0f, -k.fy, h - k.cy});
    f.near_z = near_z;
    f.far_z = far_z;
    return f;
  }
};

// Radius of a block's bounding sphere and its centre.
SLAMCAST_HD SLAMCAST_FORCEINLINE float block_radius(float voxel_size) {
  return 0.5f * 1.7320508f * static_cast<float>(kBlockSide) * voxel_size;
}
SLAMCAST_HD SLAMCAST_FORCEINLINE Vec3f block_center(const BlockCoord& b, float voxel_size) {
  const float half = 0.5f * static_cast<float>(kBlockSide - 1);
  return {(static_cast<float>(b.x * kBlockSide) + half) * voxel_size,
          (static_cast<float>(b.y * kBlockSide) + half) * voxel_size,
          (static_cast<float>(b.z * kBlockSide) + half) * voxel_size};
}

// Conservative: true when the block's bounding sphere meets the frustum.
SLAMCAST_HD SLAMCAST_FORCEINLINE bool block_in_frustum(BlockKey key, const ViewFrustum& f, float voxel_size) {
  const Vec3f c = f.world_to_camera * block_center(key.coord(), voxel_size);
  const float r = block_radius(voxel_size);
  if (c.z + r < f.near_z || c.z - r > f.far_z) return false;
  for (int i = 0; i < 4; ++i) {
    if (dot(f.side[i], c) < -r) return false;
  }
  return true;
}

// Depth range per tile of kRangeTile x kRangeTile pixels: raycasting marches
// only between the nearest and farthest block that projects onto the tile.
inline constexpr int kRangeTile = 8;

struct RangeImage {
  float* near_z = nullptr;  // per tile; +inf where no block projects
  float* far_z = nullptr;   // per tile; 0 where no block projects
  int tiles_x = 0;
  int tiles_y = 0;
};

// Screen rectangle (in tiles) and depth interval a block covers; false when it
// lies outside the view.
struct TileFootprint {
  int x0, y0, x1, y1;  // inclusive tile bounds
  float near_z, far_z;
};
SLAMCAST_HD inline bool block_footprint(BlockKey key, const Pose& world_to_camera, const Intrinsics& k,
                                        const VolumeParams& vp, int tiles_x, int tiles_y, TileFootprint* out) {
  const Vec3f o = block_origin(key.coord(), vp.voxel_size);
  // The block's extent: voxel centres 0..7 plus half a voxel on each side.
  const float lo = -0.5f * vp.voxel_size;
  const float hi = (static_cast<float>(kBlockSide) - 0.5f) * vp.voxel_size;
  float u0 = INFINITY, v0 = INFINITY, u1 = -INFINITY, v1 = -INFINITY;
  float z0 = INFINITY, z1 = -INFINITY;
  bool behind = false;
  for (int i = 0; i < 8; ++i) {
    const Vec3f corner{o.x + ((i & 1) ? hi : lo), o.y + ((i & 2) ? hi : lo), o.z + ((i & 4) ? hi : lo)};
    const Vec3f c = world_to_camera * corner;
    z0 = min_f(z0, c.z);
    z1 = max_f(z1, c.z);
    if (c.z < vp.min_depth * 0.5f) {
      behind = true;
      continue;
    }
    const float u = k.fx * c.x / c.z + k.cx;
    const float v = k.fy * c.y / c.z + k.cy;
    u0 = min_f(u0, u);
    u1 = max_f(u1, u);
    v0 = min_f(v0, v);
    v1 = max_f(v1, v);
  }
  if (z1 < vp.min_depth || z0 > vp.max_depth) return false;
  if (behind) {
    // Crosses the plane near the camera: it may cover any part of the image.
    u0 = 0.0f;
    v0 = 0.0f;
    u1 = static_cast<float>(k.width - 1);
    v1 = static_cast<float>(k.height - 1);
  }
  if (u1 < -0.5f || v1 < -0.5f || u0 > static_cast<float>(k.width) - 0.5f || v0 > static_cast<float>(k.height) - 0.5f) {
    return false;
  }
  const float tile = static_cast<float>(kRangeTile);
  out->x0 = max_int(0, floor_to_int((u0 + 0.5f) / tile));
  out->y0 = max_int(0, floor_to_int((v0 + 0.5f) / tile));
  out->x1 = min_int(tiles_x - 1, floor_to_int((u1 + 0.5f) / tile));
  out->y1 = min_int(tiles_y - 1, floor_to_int((v1 + 0.5f) / tile));
  out->near_z = max_f(z0, vp.min_depth);
  out->far_z = min_f(z1, vp.max_depth);
  return out->x0 <= out->x1 && out->y0 <= out->y1;
}

}  // namespace slamcast::fusion::detail
