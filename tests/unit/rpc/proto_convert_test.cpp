// The shared slamcast.v1 <-> core conversions: round trips, and every kind of bad pose,
// intrinsics and region rejected with the field's name.

#include <cmath>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/proto_convert.h"

namespace slamcast::rpc {
namespace {

template <typename F>
void expect_invalid(F&& convert, const std::string& words) {
  try {
    convert();
    FAIL() << "accepted; expected an error with '" << words << "'";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
  }
}

Pose turned_pose() {
  // 90 degrees about z, then a translation.
  Pose pose;
  pose.rotation = Mat3f{{0, -1, 0, 1, 0, 0, 0, 0, 1}};
  pose.translation = {1.5f, -2.0f, 0.25f};
  return pose;
}

TEST(ProtoConvert, PoseRoundTrip) {
  v1::Pose message;
  message.add_rotation(7.0f);  // to_proto replaces what was there
  to_proto(turned_pose(), message);
  ASSERT_EQ(message.rotation_size(), 9);
  const Pose back = to_pose(message, "pose");
  for (int i = 0; i < 9; ++i) EXPECT_EQ(back.rotation.m[i], turned_pose().rotation.m[i]);
  EXPECT_EQ(back.translation.x, 1.5f);
  EXPECT_EQ(back.translation.y, -2.0f);
  EXPECT_EQ(back.translation.z, 0.25f);
}

TEST(ProtoConvert, PoseAcceptsFloatNoise) {
  Pose pose = turned_pose();
  pose.rotation.m[1] = -1.0f + 2e-4f;
  v1::Pose message;
  to_proto(pose, message);
  EXPECT_NO_THROW(to_pose(message, "pose"));
}

TEST(ProtoConvert, BadPosesNameTheField) {
  v1::Pose good;
  to_proto(turned_pose(), good);

  v1::Pose short_rotation = good;
  short_rotation.mutable_rotation()->RemoveLast();
  expect_invalid([&] { to_pose(short_rotation, "frame.pose"); }, "frame.pose: rotation needs exactly 9 values");

  v1::Pose nan_rotation = good;
  nan_rotation.set_rotation(4, std::numeric_limits<float>::quiet_NaN());
  expect_invalid([&] { to_pose(nan_rotation, "frame.pose"); }, "frame.pose: rotation is not finite");

  v1::Pose scaled = good;
  for (int i = 0; i < 9; ++i) scaled.set_rotation(i, 2.0f * good.rotation(i));
  expect_invalid([&] { to_pose(scaled, "view.pose"); }, "view.pose: rotation is not orthonormal");

  v1::Pose mirrored = good;
  for (int i = 6; i < 9; ++i) mirrored.set_rotation(i, -good.rotation(i));
  expect_invalid([&] { to_pose(mirrored, "pose"); }, "reflection");

  v1::Pose far_away = good;
  far_away.mutable_translation()->set_y(std::numeric_limits<float>::infinity());
  expect_invalid([&] { to_pose(far_away, "camera.pose"); }, "camera.pose: translation is not finite");
}

TEST(ProtoConvert, IntrinsicsRoundTripAndLimits) {
  const Intrinsics k{640, 480, 525.0f, -525.0f, 319.5f, 239.5f};
  v1::Intrinsics message;
  to_proto(k, message);
  EXPECT_EQ(to_intrinsics(message, "k"), k);

  v1::Intrinsics largest = message;
  largest.set_width(kMaxImageSide);
  largest.set_height(kMaxImageSide);
  EXPECT_NO_THROW(to_intrinsics(largest, "k"));

  v1::Intrinsics wide = message;
  wide.set_width(kMaxImageSide + 1);
  expect_invalid([&] { to_intrinsics(wide, "hello.depth_intrinsics"); },
                 "hello.depth_intrinsics: width and height must be 1..8192, got 8193x480");
  v1::Intrinsics empty = message;
  empty.set_height(0);
  expect_invalid([&] { to_intrinsics(empty, "k"); }, "width and height");
  v1::Intrinsics no_focal = message;
  no_focal.set_fx(0);
  expect_invalid([&] { to_intrinsics(no_focal, "view.intrinsics"); }, "view.intrinsics: focal lengths");
  v1::Intrinsics nan_centre = message;
  nan_centre.set_cy(std::numeric_limits<float>::quiet_NaN());
  expect_invalid([&] { to_intrinsics(nan_centre, "k"); }, "principal point");
}

TEST(ProtoConvert, Vec3) {
  v1::Vec3 message;
  to_proto(Vec3f{1, 2, 3}, message);
  const Vec3f v = to_vec3(message, "box.min");
  EXPECT_EQ(v.x, 1);
  EXPECT_EQ(v.y, 2);
  EXPECT_EQ(v.z, 3);
  message.set_z(std::numeric_limits<float>::infinity());
  expect_invalid([&] { to_vec3(message, "box.min"); }, "box.min: coordinates must be finite");
}

v1::Region box_region(Vec3f min, Vec3f max) {
  v1::Region region;
  to_proto(min, *region.mutable_box()->mutable_min());
  to_proto(max, *region.mutable_box()->mutable_max());
  return region;
}

v1::Region frustum_region(float near, float far) {
  v1::Region region;
  auto* f = region.mutable_frustum();
  to_proto(turned_pose(), *f->mutable_pose());
  to_proto(Intrinsics{640, 480, 525.0f, 525.0f, 319.5f, 239.5f}, *f->mutable_intrinsics());
  f->set_near(near);
  f->set_far(far);
  return region;
}

TEST(ProtoConvert, Regions) {
  EXPECT_NO_THROW(check_region(box_region({0, 0, 0}, {1, 1, 1})));
  EXPECT_NO_THROW(check_region(box_region({1, 1, 1}, {1, 1, 1})));  // a point
  EXPECT_NO_THROW(check_region(frustum_region(0.0f, 3.0f)));

  expect_invalid([] { check_region(v1::Region{}); }, "region: needs a frustum or a box");
  expect_invalid([] { check_region(box_region({0, 2, 0}, {1, 1, 1}), "reset.region"); },
                 "reset.region.box: min must not exceed max");
  expect_invalid([] { check_region(box_region({0, 0, NAN}, {1, 1, 1})); }, "region.box: corners must be finite");
  expect_invalid([] { check_region(frustum_region(2.0f, 1.0f)); }, "region.frustum: need 0 <= near < far");
  expect_invalid([] { check_region(frustum_region(-1.0f, 1.0f)); }, "near < far");

  v1::Region no_pose = frustum_region(0.1f, 2.0f);
  no_pose.mutable_frustum()->clear_pose();
  expect_invalid([&] { check_region(no_pose); }, "region.frustum: needs pose and intrinsics");
  v1::Region bad_pose = frustum_region(0.1f, 2.0f);
  bad_pose.mutable_frustum()->mutable_pose()->set_rotation(0, 3.0f);
  expect_invalid([&] { check_region(bad_pose); }, "region.frustum.pose: rotation is not orthonormal");
  v1::Region bad_intrinsics = frustum_region(0.1f, 2.0f);
  bad_intrinsics.mutable_frustum()->mutable_intrinsics()->set_width(0);
  expect_invalid([&] { check_region(bad_intrinsics); }, "region.frustum.intrinsics: width and height");
}

}  // namespace
}  // namespace slamcast::rpc
