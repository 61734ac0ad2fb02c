#pragma once
// A viewer's view volume as block-visibility test, for visible-first requests. Conservative:
// a block whose bounding sphere touches the frustum counts as visible.

#include <array>

#include "slamcast/core/block_key.h"
#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"

namespace slamcast::model_server {

class BlockFrustum {
 public:
  // camera_to_world: the viewer's pose; depth range [near, far] in metres (0 <= near < far).
  // Throws Error(kInvalidArgument) for invalid intrinsics or depth range.
  BlockFrustum(const Pose& camera_to_world, const Intrinsics& intrinsics, float near, float far, float voxel_size);

  // Whether the cubes of block `key` (it spans eight voxels plus the cube reaching into the
  // next block) may be inside the view.
  bool visible(BlockKey key) const;
  // Squared distance from the camera centre to the block centre (metres^2).
  float distance2(BlockKey key) const;

 private:
  Vec3f centre(BlockKey key) const;

  Pose world_to_camera_;
  float near_, far_;
  float block_size_, radius_;
  // Side planes through the camera centre: dot(normal, p_camera) >= 0 inside (unit normals).
  std::array<Vec3f, 4> planes_;
};

}  // namespace slamcast::model_server
