#pragma once
// Which voxel blocks a scene reset's region covers. A block stands for the cube spanned by its
// voxel centres, [8 b, 8 b + 7] voxel sizes along each axis (core/voxel.h):
//  * box: the block is inside when its cube and the box intersect (touching counts);
//  * frustum: when the sphere around its cube reaches into the view volume between near and
//    far (camera depth, metres), so a block on the frustum's edge goes too;
//  * no shape: every block (a reset of all the blocks in view).

#include <array>

#include "slamcast/core/block_key.h"
#include "slamcast/core/math.h"
#include "slamcast/v1/types.pb.h"

namespace slamcast::reconstruction {

class BlockRegion {
 public:
  // Throws Error(kInvalidArgument) naming the field (rpc::check_region) for a malformed region
  // and for a voxel size that is not positive.
  BlockRegion(const v1::Region& region, float voxel_size);

  bool everything() const { return shape_ == Shape::kEverything; }
  bool contains(BlockKey key) const;

 private:
  enum class Shape { kEverything, kBox, kFrustum };
  Shape shape_ = Shape::kEverything;
  float voxel_size_;
  Vec3f min_, max_;  // box
  Pose world_to_camera_;  // frustum
  float near_ = 0, far_ = 0, radius_ = 0;
  std::array<Vec3f, 4> sides_;  // inward unit normals of the side planes through the camera centre
};

}  // namespace slamcast::reconstruction
