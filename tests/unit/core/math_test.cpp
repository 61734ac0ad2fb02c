#include <gtest/gtest.h>

#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"

namespace slamcast {
namespace {

Pose rotation_z(float angle, Vec3f t) {
  Pose p;
  const float c = std::cos(angle), s = std::sin(angle);
  p.rotation = Mat3f{{c, -s, 0, s, c, 0, 0, 0, 1}};
  p.translation = t;
  return p;
}

TEST(Pose, InverseUndoesTheTransform) {
  const Pose p = rotation_z(0.7f, {1, 2, 3});
  const Vec3f x{0.3f, -1.2f, 4.0f};
  const Vec3f back = p.inverse() * (p * x);
  EXPECT_NEAR(back.x, x.x, 1e-5);
  EXPECT_NEAR(back.y, x.y, 1e-5);
  EXPECT_NEAR(back.z, x.z, 1e-5);
  const Pose id = p * p.inverse();
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(id.rotation.m[i], Mat3f::identity().m[i], 1e-6);
}

TEST(Pose, FromMatrix4ReadsRowMajor) {
  const double m[16] = {0, -1, 0, 5, 1, 0, 0, 6, 0, 0, 1, 7, 0, 0, 0, 1};
  const Pose p = Pose::from_matrix4(m);
  const Vec3f y = p * Vec3f{1, 0, 0};
  EXPECT_FLOAT_EQ(y.x, 5);
  EXPECT_FLOAT_EQ(y.y, 7);
  EXPECT_FLOAT_EQ(y.z, 7);
}

TEST(Intrinsics, ProjectInvertsUnprojectAlsoWithNegativeFy) {
  for (float fy : {585.0f, -480.0f}) {
    const Intrinsics k{640, 480, 585.0f, fy, 320.0f, 240.0f};
    const Vec3f p = k.unproject(100.5f, 37.25f, 2.5f);
    const Vec2f uv = k.project(p);
    EXPECT_NEAR(uv.x, 100.5f, 1e-3);
    EXPECT_NEAR(uv.y, 37.25f, 1e-3);
  }
}

TEST(Intrinsics, DownsampledKeepsPixelCentres) {
  const Intrinsics k{640, 480, 585.0f, 585.0f, 319.5f, 239.5f};
  const Intrinsics k1 = k.downsampled(1);
  EXPECT_EQ(k1.width, 320);
  EXPECT_FLOAT_EQ(k1.cx, 159.5f);
  EXPECT_FLOAT_EQ(k1.fx, 292.5f);
}

}  // namespace
}  // namespace slamcast
