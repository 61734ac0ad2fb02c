#pragma once
// Voxel and voxel-block types shared by fusion, the model server, the codecs and
// the clients.
//
// Conventions (every library relies on them):
//  * A block holds kBlockSide^3 = 512 voxels; voxel (x, y, z) inside a block has
//    linear index x + 8*y + 64*z.
//  * Block (bx, by, bz) covers voxels [8*bx, 8*bx + 8) etc. along each axis; the
//    world position of voxel (i, j, k) (global voxel coordinates) is
//    (i, j, k) * voxel_size, i.e. voxel centres sit on the integer lattice.
//  * TsdfVoxel::tsdf is the signed distance divided by the truncation distance,
//    clamped to [-1, 1]: positive in front of the surface (free space), negative
//    behind it. weight == 0 means "never observed"; such a voxel carries no surface.
//  * A Marching-Cubes case has bit i set when corner i is inside (tsdf < 0);
//    corners with weight 0 make the case 0. Cases 0 and 255 produce no triangles
//    and are stored as all-zero McVoxels (case and colour), as in the paper.

#include <array>
#include <cstddef>
#include <cstdint>

#include "slamcast/core/hd.h"

namespace slamcast {

inline constexpr int kBlockSide = 8;
inline constexpr int kBlockVoxels = kBlockSide * kBlockSide * kBlockSide;

SLAMCAST_HD constexpr int voxel_index(int x, int y, int z) {
  return x + kBlockSide * y + kBlockSide * kBlockSide * z;
}

struct Rgb8 {
  uint8_t r = 0;
  uint8_t g = 0;
  uint8_t b = 0;
  SLAMCAST_HD friend constexpr bool operator==(const Rgb8& a, const Rgb8& c) {
    return a.r == c.r && a.g == c.g && a.b == c.b;
  }
};

// 12 bytes: tsdf (float), weight (float), RGB8 plus one byte of padding.
struct TsdfVoxel {
  float tsdf = 1.0f;
  float weight = 0.0f;
  uint8_t r = 0;
  uint8_t g = 0;
  uint8_t b = 0;
  uint8_t pad = 0;

  SLAMCAST_HD constexpr bool observed() const { return weight > 0.0f; }
  SLAMCAST_HD friend constexpr bool operator==(const TsdfVoxel& a, const TsdfVoxel& c) {
    return a.tsdf == c.tsdf && a.weight == c.weight && a.r == c.r && a.g == c.g && a.b == c.b;
  }
};
static_assert(sizeof(TsdfVoxel) == 12);

// 4 bytes: Marching-Cubes case index plus RGB8.
struct McVoxel {
  uint8_t mc_case = 0;
  uint8_t r = 0;
  uint8_t g = 0;
  uint8_t b = 0;

  SLAMCAST_HD constexpr bool has_surface() const { return mc_case != 0 && mc_case != 255; }
  SLAMCAST_HD friend constexpr bool operator==(const McVoxel& a, const McVoxel& c) {
    return a.mc_case == c.mc_case && a.r == c.r && a.g == c.g && a.b == c.b;
  }
};
static_assert(sizeof(McVoxel) == 4);

struct TsdfBlock {
  std::array<TsdfVoxel, kBlockVoxels> voxels{};
  SLAMCAST_HD TsdfVoxel& at(int x, int y, int z) { return voxels[voxel_index(x, y, z)]; }
  SLAMCAST_HD const TsdfVoxel& at(int x, int y, int z) const { return voxels[voxel_index(x, y, z)]; }
  friend bool operator==(const TsdfBlock& a, const TsdfBlock& b) { return a.voxels == b.voxels; }
};
static_assert(sizeof(TsdfBlock) == 6144);

struct McBlock {
  std::array<McVoxel, kBlockVoxels> voxels{};
  SLAMCAST_HD McVoxel& at(int x, int y, int z) { return voxels[voxel_index(x, y, z)]; }
  SLAMCAST_HD const McVoxel& at(int x, int y, int z) const { return voxels[voxel_index(x, y, z)]; }
  // True when no voxel produces triangles (the block can be dropped by clients).
  bool empty() const {
    for (const McVoxel& v : voxels) {
      if (v.mc_case != 0) return false;
    }
    return true;
  }
  friend bool operator==(const McBlock& a, const McBlock& b) { return a.voxels == b.voxels; }
};
static_assert(sizeof(McBlock) == 2048);

}  // namespace slamcast
