// The blocks a reset region covers: boxes by cube intersection, frustums by the block's sphere,
// no shape = every block; malformed regions name the field.

#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "slamcast/core/error.h"
#include "slamcast/reconstruction/block_region.h"
#include "slamcast/rpc/proto_convert.h"

namespace slamcast::reconstruction {
namespace {

constexpr float kVoxel = 0.01f;  // blocks of 8 cm; block b's cube spans [0.08 b, 0.08 b + 0.07] m

v1::Region box(Vec3f min, Vec3f max) {
  v1::Region region;
  rpc::to_proto(min, *region.mutable_box()->mutable_min());
  rpc::to_proto(max, *region.mutable_box()->mutable_max());
  return region;
}

// A camera at the origin looking along +z (identity pose), 90 degrees across.
v1::Region frustum(float near, float far) {
  v1::Region region;
  rpc::to_proto(Pose::identity(), *region.mutable_frustum()->mutable_pose());
  rpc::to_proto(Intrinsics{100, 100, 50.0f, 50.0f, 49.5f, 49.5f}, *region.mutable_frustum()->mutable_intrinsics());
  region.mutable_frustum()->set_near(near);
  region.mutable_frustum()->set_far(far);
  return region;
}

TEST(BlockRegion, NoShapeIsEverything) {
  const BlockRegion region(v1::Region{}, kVoxel);
  EXPECT_TRUE(region.everything());
  EXPECT_TRUE(region.contains(BlockKey(1000, -1000, 3)));
}

TEST(BlockRegion, BoxesTakeTheBlocksWhoseCubesTheyMeet) {
  const BlockRegion region(box({0.10f, 0.0f, 0.0f}, {0.20f, 0.05f, 0.05f}), kVoxel);
  EXPECT_FALSE(region.everything());
  EXPECT_TRUE(region.contains(BlockKey(1, 0, 0)));   // [0.08, 0.15]
  EXPECT_TRUE(region.contains(BlockKey(2, 0, 0)));   // [0.16, 0.23]
  EXPECT_FALSE(region.contains(BlockKey(0, 0, 0)));  // [0, 0.07]
  EXPECT_FALSE(region.contains(BlockKey(3, 0, 0)));  // [0.24, 0.31]
  EXPECT_FALSE(region.contains(BlockKey(1, 1, 0)));  // y [0.08, 0.15]
  EXPECT_FALSE(region.contains(BlockKey(1, 0, -1)));  // z [-0.08, -0.01]
  // A flat box reaching just into the end of block 2's cube (0.23).
  EXPECT_TRUE(BlockRegion(box({0.225f, 0, 0}, {0.235f, 0, 0}), kVoxel).contains(BlockKey(2, 0, 0)));
  // Between two cubes (0.07 .. 0.08) there is no block.
  const BlockRegion gap(box({0.072f, 0.01f, 0.01f}, {0.078f, 0.02f, 0.02f}), kVoxel);
  EXPECT_FALSE(gap.contains(BlockKey(0, 0, 0)));
  EXPECT_FALSE(gap.contains(BlockKey(1, 0, 0)));
  // Negative coordinates: block -1 spans [-0.08, -0.01].
  const BlockRegion negative(box({-0.05f, -0.05f, -0.05f}, {-0.02f, -0.02f, -0.02f}), kVoxel);
  EXPECT_TRUE(negative.contains(BlockKey(-1, -1, -1)));
  EXPECT_FALSE(negative.contains(BlockKey(0, 0, 0)));
}

TEST(BlockRegion, FrustumsTakeTheBlocksTheirViewReaches) {
  const BlockRegion region(frustum(0.5f, 1.0f), kVoxel);
  const auto at = [](float x, float y, float z) {
    // The block whose cube centre is nearest (x, y, z).
    return BlockKey(static_cast<int>(std::floor(x / 0.08f)), static_cast<int>(std::floor(y / 0.08f)),
                    static_cast<int>(std::floor(z / 0.08f)));
  };
  EXPECT_TRUE(region.contains(at(0.0f, 0.0f, 0.75f)));
  EXPECT_TRUE(region.contains(at(0.6f, 0.0f, 0.75f)));    // x/z = 0.8 < 1: inside the side planes
  EXPECT_FALSE(region.contains(at(1.2f, 0.0f, 0.75f)));   // x/z = 1.6: beside the view
  EXPECT_FALSE(region.contains(at(0.0f, 0.0f, 0.2f)));    // nearer than near
  EXPECT_FALSE(region.contains(at(0.0f, 0.0f, 1.5f)));    // beyond far
  EXPECT_FALSE(region.contains(at(0.0f, 0.0f, -0.75f)));  // behind the camera
  EXPECT_FALSE(region.contains(at(0.0f, -1.5f, 0.75f)));  // below the view

  // A camera moved to (10, 0, 0) sees its own blocks, not those of the origin's view.
  v1::Region moved = frustum(0.5f, 1.0f);
  moved.mutable_frustum()->mutable_pose()->mutable_translation()->set_x(10.0f);
  const BlockRegion shifted(moved, kVoxel);
  EXPECT_TRUE(shifted.contains(at(10.0f, 0.0f, 0.75f)));
  EXPECT_FALSE(shifted.contains(at(0.0f, 0.0f, 0.75f)));
}

TEST(BlockRegion, MalformedRegionsAreRejected) {
  const auto expect_invalid = [](const v1::Region& region, float voxel, const std::string& words) {
    try {
      BlockRegion r(region, voxel);
      FAIL() << "accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
      EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
    }
  };
  expect_invalid(box({1, 0, 0}, {0, 1, 1}), kVoxel, "region.box: min must not exceed max");
  expect_invalid(frustum(1.0f, 0.5f), kVoxel, "region.frustum: need 0 <= near < far");
  v1::Region mirrored = frustum(0.5f, 1.0f);
  mirrored.mutable_frustum()->mutable_pose()->set_rotation(8, -1.0f);
  expect_invalid(mirrored, kVoxel, "region.frustum.pose: rotation is a reflection");
  expect_invalid(box({0, 0, 0}, {1, 1, 1}), 0.0f, "voxel size");
}

}  // namespace
}  // namespace slamcast::reconstruction
