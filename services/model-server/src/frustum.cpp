#include "slamcast/model_server/frustum.h"

#include <algorithm>
#include <cmath>

#include "slamcast/core/error.h"
#include "slamcast/core/voxel.h"

namespace slamcast::model_server {

BlockFrustum::BlockFrustum(const Pose& camera_to_world, const Intrinsics& intrinsics, float near, float far,
                           float voxel_size)
    : world_to_camera_(camera_to_world.inverse()), near_(near), far_(far) {
  require(intrinsics.valid(), ErrorCode::kInvalidArgument, "view frustum: invalid intrinsics");
  require(std::isfinite(near) && std::isfinite(far) && near >= 0 && far > near, ErrorCode::kInvalidArgument,
          "view frustum: need 0 <= near < far");
  require(std::isfinite(voxel_size) && voxel_size > 0, ErrorCode::kInvalidArgument, "view frustum: bad voxel size");
  block_size_ = voxel_size * kBlockSide;
  radius_ = 0.5f * block_size_ * std::sqrt(3.0f);
  // x/z and y/z ranges of the image (a negative focal length flips them).
  const float x0 = (0.0f - 0.5f - intrinsics.cx) / intrinsics.fx;
  const float x1 = (static_cast<float>(intrinsics.width) - 0.5f - intrinsics.cx) / intrinsics.fx;
  const float y0 = (0.0f - 0.5f - intrinsics.cy) / intrinsics.fy;
  const float y1 = (static_cast<float>(intrinsics.height) - 0.5f - intrinsics.cy) / intrinsics.fy;
  const float xmin = std::min(x0, x1), xmax = std::max(x0, x1);
  const float ymin = std::min(y0, y1), ymax = std::max(y0, y1);
  // Inside: x - xmin z >= 0, xmax z - x >= 0, and the same for y.
  planes_ = {normalized(Vec3f{1, 0, -xmin}), normalized(Vec3f{-1, 0, xmax}), normalized(Vec3f{0, 1, -ymin}),
             normalized(Vec3f{0, -1, ymax})};
}

Vec3f BlockFrustum::centre(BlockKey key) const {
  const BlockCoord c = key.coord();
  // Voxel centres of the block span [8b, 8b + 7] voxels; its cubes reach 8b + 8.
  return Vec3f{(static_cast<float>(c.x) + 0.5f) * block_size_, (static_cast<float>(c.y) + 0.5f) * block_size_,
               (static_cast<float>(c.z) + 0.5f) * block_size_};
}

bool BlockFrustum::visible(BlockKey key) const {
  const Vec3f p = world_to_camera_ * centre(key);
  if (p.z < near_ - radius_ || p.z > far_ + radius_) return false;
  for (const Vec3f& n : planes_) {
    if (dot(n, p) < -radius_) return false;
  }
  return true;
}

float BlockFrustum::distance2(BlockKey key) const {
  const Vec3f p = world_to_camera_ * centre(key);
  return dot(p, p);
}

}  // namespace slamcast::model_server
