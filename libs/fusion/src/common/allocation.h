#pragma once
// Allocation: the blocks a depth pixel marks are those its viewing ray passes
// through inside the truncation band, z in [d - truncation, d + truncation]
// (camera z). They are found exactly by a 3-D digital differential analyser
// (Amanatides and Woo) over the block grid, so no block the band touches is
// missed, whatever the voxel size or viewing angle.

#include "common/volume.h"

namespace slamcast::fusion::detail {

// A frame's pose and intrinsics as allocation needs them, computed once on the
// host: camera-to-world rotation and camera centre scaled into block space (one
// unit per block; block b spans the voxel centres 8b .. 8b + 7, i.e. the world
// interval [(8b - 0.5) s, (8b + 7.5) s), hence the offset of half a voxel).
struct BandFrame {
  Mat3f rotation;  // R / block_size
  Vec3f origin;    // t / block_size + 1/16
  float inv_fx = 1, inv_fy = 1, cx = 0, cy = 0;
  float truncation = 0;

  static BandFrame make(const Pose& camera_to_world, const Intrinsics& k, const VolumeParams& vp) {
    BandFrame f;
    for (int i = 0; i < 9; ++i) f.rotation.m[i] = camera_to_world.rotation.m[i] * vp.inv_block_size;
    const float half_voxel = 0.5f / static_cast<float>(kBlockSide);
    f.origin = Vec3f{camera_to_world.translation.x * vp.inv_block_size + half_voxel,
                     camera_to_world.translation.y * vp.inv_block_size + half_voxel,
                     camera_to_world.translation.z * vp.inv_block_size + half_voxel};
    f.inv_fx = 1.0f / k.fx;
    f.inv_fy = 1.0f / k.fy;
    f.cx = k.cx;
    f.cy = k.cy;
    f.truncation = vp.truncation;
    return f;
  }
};

// Calls visit(BlockCoord) for every block cell the segment a -> b (block space)
// passes through, start to end, each once; consecutive cells share a face.
template <class Visit>
SLAMCAST_HD SLAMCAST_FORCEINLINE void walk_cells(const Vec3f& a, const Vec3f& b, Visit&& visit) {
  int cx = floor_to_int(a.x), cy = floor_to_int(a.y), cz = floor_to_int(a.z);
  const int ex = floor_to_int(b.x), ey = floor_to_int(b.y), ez = floor_to_int(b.z);
  const int sx = ex > cx ? 1 : (ex < cx ? -1 : 0);
  const int sy = ey > cy ? 1 : (ey < cy ? -1 : 0);
  const int sz = ez > cz ? 1 : (ez < cz ? -1 : 0);
  // Ray parameter (0 at a, 1 at b) of the next cell boundary per axis, and its
  // increment; infinite on axes that stay in their cell.
  const float dx = sx ? 1.0f / fabsf(b.x - a.x) : INFINITY;
  const float dy = sy ? 1.0f / fabsf(b.y - a.y) : INFINITY;
  const float dz = sz ? 1.0f / fabsf(b.z - a.z) : INFINITY;
  float tx = sx > 0 ? (static_cast<float>(cx + 1) - a.x) * dx : (sx < 0 ? (a.x - static_cast<float>(cx)) * dx : INFINITY);
  float ty = sy > 0 ? (static_cast<float>(cy + 1) - a.y) * dy : (sy < 0 ? (a.y - static_cast<float>(cy)) * dy : INFINITY);
  float tz = sz > 0 ? (static_cast<float>(cz + 1) - a.z) * dz : (sz < 0 ? (a.z - static_cast<float>(cz)) * dz : INFINITY);
  visit(BlockCoord{cx, cy, cz});
  // Exactly as many unit steps as the end cell is away, each on an axis that
  // has not reached it, so the walk ends in b's cell even where rounding is unkind.
  for (int remaining = sx * (ex - cx) + sy * (ey - cy) + sz * (ez - cz); remaining > 0; --remaining) {
    if (tx <= ty && tx <= tz) {
      cx += sx;
      tx = cx == ex ? INFINITY : tx + dx;
    } else if (ty <= tz) {
      cy += sy;
      ty = cy == ey ? INFINITY : ty + dy;
    } else {
      cz += sz;
      tz = cz == ez ? INFINITY : tz + dz;
    }
    visit(BlockCoord{cx, cy, cz});
  }
}

// Visits the blocks of pixel (x, y): those the pixel ray passes through with
// camera z in [d - truncation, d + truncation], for a valid depth d.
template <class Visit>
SLAMCAST_HD SLAMCAST_FORCEINLINE void visit_pixel_blocks(const DepthView& depth, const BandFrame& f, int x, int y,
                                                         Visit&& visit) {
  const float d = depth.at(x, y);
  if (!(d > 0.0f)) return;
  const float rx = (static_cast<float>(x) - f.cx) * f.inv_fx;
  const float ry = (static_cast<float>(y) - f.cy) * f.inv_fy;
  const Mat3f& r = f.rotation;
  const Vec3f w{r.m[0] * rx + r.m[1] * ry + r.m[2], r.m[3] * rx + r.m[4] * ry + r.m[5],
                r.m[6] * rx + r.m[7] * ry + r.m[8]};
  const float z0 = max_f(d - f.truncation, 1e-3f);
  const float z1 = d + f.truncation;
  const Vec3f a{f.origin.x + w.x * z0, f.origin.y + w.y * z0, f.origin.z + w.z * z0};
  const Vec3f b{f.origin.x + w.x * z1, f.origin.y + w.y * z1, f.origin.z + w.z * z1};
  walk_cells(a, b, [&](const BlockCoord& c) {
    if (BlockKey::in_range(c.x, c.y, c.z)) visit(BlockKey(c));
  });
}

}  // namespace slamcast::fusion::detail
