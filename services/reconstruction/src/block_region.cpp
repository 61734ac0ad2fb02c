#include "slamcast/reconstruction/block_region.h"

#include <cmath>

#include "slamcast/core/error.h"
#include "slamcast/core/voxel.h"
#include "slamcast/rpc/proto_convert.h"

namespace slamcast::reconstruction {
namespace {

constexpr float kCubeSpan = static_cast<float>(kBlockSide - 1);  // voxel sizes from first to last centre

}  // namespace

BlockRegion::BlockRegion(const v1::Region& region, float voxel_size) : voxel_size_(voxel_size) {
  require(std::isfinite(voxel_size) && voxel_size > 0, ErrorCode::kInvalidArgument, "region: voxel size must be > 0");
  if (region.shape_case() == v1::Region::SHAPE_NOT_SET) return;
  rpc::check_region(region);
  if (region.has_box()) {
    shape_ = Shape::kBox;
    min_ = rpc::to_vec3(region.box().min(), "region.box.min");
    max_ = rpc::to_vec3(region.box().max(), "region.box.max");
    return;
  }
  shape_ = Shape::kFrustum;
  const v1::ViewFrustum& f = region.frustum();
  world_to_camera_ = rpc::to_pose(f.pose(), "region.frustum.pose").inverse();
  const Intrinsics k = rpc::to_intrinsics(f.intrinsics(), "region.frustum.intrinsics");
  near_ = f.near();
  far_ = f.far();
  radius_ = 0.5f * kCubeSpan * voxel_size * std::sqrt(3.0f);
  // Pixel u = fx x / z + cx lies in [-0.5, width - 0.5] <=> fx x + (cx + 0.5) z >= 0 and
  // (width - 0.5 - cx) z - fx x >= 0 for z > 0 (whatever the sign of fx); likewise v.
  const float w = static_cast<float>(k.width) - 0.5f;
  const float h = static_cast<float>(k.height) - 0.5f;
  sides_ = {normalized(Vec3f{k.fx, 0.0f, k.cx + 0.5f}), normalized(Vec3f{-k.fx, 0.0f, w - k.cx}),
            normalized(Vec3f{0.0f, k.fy, k.cy + 0.5f}), normalized(Vec3f{0.0f, -k.fy, h - k.cy})};
}

bool BlockRegion::contains(BlockKey key) const {
  if (shape_ == Shape::kEverything) return true;
  const BlockCoord b = key.coord();
  const Vec3f lo{static_cast<float>(b.x * kBlockSide) * voxel_size_, static_cast<float>(b.y * kBlockSide) * voxel_size_,
                 static_cast<float>(b.z * kBlockSide) * voxel_size_};
  const float span = kCubeSpan * voxel_size_;
  if (shape_ == Shape::kBox) {
    return lo.x <= max_.x && min_.x <= lo.x + span && lo.y <= max_.y && min_.y <= lo.y + span && lo.z <= max_.z &&
           min_.z <= lo.z + span;
  }
  const Vec3f p = world_to_camera_ * (lo + Vec3f{0.5f * span, 0.5f * span, 0.5f * span});
  if (p.z < near_ - radius_ || p.z > far_ + radius_) return false;
  for (const Vec3f& n : sides_) {
    if (dot(n, p) < -radius_) return false;
  }
  return true;
}

}  // namespace slamcast::reconstruction
