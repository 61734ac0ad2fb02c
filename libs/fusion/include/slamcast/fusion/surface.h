#pragma once
// The surface of a TSDF block model as points: the vertices a Marching-Cubes
// mesh of it has (each voxel-grid edge of a fully observed cube whose two ends
// have opposite signs, at the linearly interpolated zero crossing). Tests compare
// them with ground truth, benchmarks with other reconstructions.

#include <span>
#include <vector>

#include "slamcast/core/math.h"
#include "slamcast/core/voxel.h"
#include "slamcast/fusion/pipeline.h"

namespace slamcast::fusion {

struct SurfacePoint {
  Vec3f position;  // world, metres
  Rgb8 color;
};

// Throws Error(kInvalidArgument) for voxel_size <= 0. Points sorted by edge
// (deterministic for a given model).
std::vector<SurfacePoint> surface_points(std::span<const BlockRecord> blocks, float voxel_size);

}  // namespace slamcast::fusion
