#pragma once
// Point levels of detail of an MC block (paper section 4.3): level 0 has one point per voxel
// with a surface, level 1 one point per 2x2x2 voxels, level 2 one per 4x4x4 voxels (groups
// aligned to the block, so blocks never share a group). A voxel's point is the centroid of the
// midpoints of its cut edges (the vertices its triangles use); a group's point and colour are
// the means over the group's surface voxels (colour rounded to nearest).

#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/math.h"
#include "slamcast/core/voxel.h"

namespace slamcast::mc {

inline constexpr int kLodLevels = 3;

// Voxels per axis that one point of `level` stands for: 1, 2, 4.
constexpr int lod_group_side(int level) { return 1 << level; }

struct PointCloud {
  std::vector<Vec3f> positions;
  std::vector<Rgb8> colours;

  size_t size() const { return positions.size(); }
  bool empty() const { return positions.empty(); }
  void clear();
  void append(const PointCloud& other);
};

// Appends the points of `level` (0..kLodLevels-1; anything else is kInvalidArgument).
void append_lod_points(BlockKey key, const McBlock& block, float voxel_size, int level, PointCloud& points);

}  // namespace slamcast::mc
