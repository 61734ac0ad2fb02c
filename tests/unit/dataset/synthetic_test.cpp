#include <gtest/gtest.h>

#include <cmath>
#include <numeric>
#include <random>

#include "slamcast/core/thread_pool.h"
#include "slamcast/dataset/synthetic_scene.h"
#include "slamcast/dataset/synthetic_sequence.h"
#include "test_util.h"

namespace slamcast::dataset {
namespace {

using test::expect_error;

// Camera at eye looking at target, z up (camera x right, y down, z forward).
Pose look_at(Vec3f eye, Vec3f target) {
  const Vec3f f = normalized(target - eye);
  const Vec3f r = normalized(cross(f, Vec3f{0, 0, 1}));
  const Vec3f d = cross(f, r);
  Pose p;
  p.rotation = Mat3f{{r.x, d.x, f.x, r.y, d.y, f.y, r.z, d.z, f.z}};
  p.translation = eye;
  return p;
}

const Intrinsics kVga{640, 480, 525.0f, 525.0f, 319.5f, 239.5f};

RenderOptions exact_options(Intrinsics k = kVga) {
  RenderOptions o;
  o.intrinsics = k;
  return o;
}

// World point seen at pixel (x, y) with depth z.
Vec3f world_point(const Pose& pose, const Intrinsics& k, int x, int y, float z) {
  return pose * k.unproject(static_cast<float>(x), static_cast<float>(y), z);
}

TEST(SyntheticScene, SignedDistancesOfPrimitivesAreExact) {
  SyntheticScene s({-2, -2, 0}, {2, 2, 3});
  const int32_t sphere = s.add_sphere({{0, 0, 1}, 0.5f}, {});
  const int32_t box = s.add_box({{1, 1, 0.5f}, {0.2f, 0.3f, 0.5f}, 0.0f}, {});
  const int32_t cyl = s.add_cylinder({{-1, -1, 1}, 0.3f, 0.4f}, {});
  // Room: distance to the nearest wall, negative outside.
  EXPECT_FLOAT_EQ(s.signed_distance({0, -1.5f, 2.5f}), 0.5f);
  EXPECT_NEAR(s.signed_distance({0, 0, -1}), -1.0f, 1e-6f);
  EXPECT_NEAR(s.signed_distance({3, 3, 1.5f}), -std::sqrt(2.0f), 1e-6f);
  // Sphere: inside and outside.
  EXPECT_NEAR(s.signed_distance({0, 0, 1.2f}), -0.3f, 1e-6f);
  EXPECT_NEAR(s.signed_distance({0.3f, 0.4f, 1}), 0.0f, 1e-6f);
  EXPECT_EQ(s.nearest_surface({0, 0, 1.7f}).surface, sphere);
  // Box: off a corner the distance is Euclidean to the corner.
  EXPECT_NEAR(s.signed_distance({1.3f, 1.4f, 1.2f}), std::sqrt(0.01f + 0.01f + 0.04f), 1e-6f);
  EXPECT_NEAR(s.signed_distance({1.0f, 1.05f, 0.5f}), -0.2f, 1e-6f);
  EXPECT_EQ(s.nearest_surface({1.3f, 1.0f, 0.5f}).surface, box);
  // Cylinder: beside the side, above the cap and off the rim.
  EXPECT_NEAR(s.signed_distance({-0.5f, -1, 1}), 0.2f, 1e-6f);
  EXPECT_NEAR(s.signed_distance({-1, -1, 1.6f}), 0.2f, 1e-6f);
  EXPECT_NEAR(s.signed_distance({-1 + 0.6f, -1, 1.8f}), 0.5f, 1e-6f);
  EXPECT_EQ(s.nearest_surface({-1, -1, 1.5f}).surface, cyl);
  EXPECT_NEAR(norm(s.surface_normal(cyl, {-1, -1, 1.5f}) - Vec3f{0, 0, 1}), 0.0f, 1e-6f);
  EXPECT_NEAR(norm(s.surface_normal(box, {1.3f, 1.0f, 0.5f}) - Vec3f{1, 0, 0}), 0.0f, 1e-6f);
}

TEST(SyntheticScene, RefusesDegeneratePrimitives) {
  expect_error([] { SyntheticScene({0, 0, 0}, {1, 0, 1}); }, ErrorCode::kInvalidArgument, "minimum corner");
  SyntheticScene s({-1, -1, 0}, {1, 1, 2});
  expect_error([&] { s.add_sphere({{0, 0, 1}, 0.0f}, {}); }, ErrorCode::kInvalidArgument, "radius");
  expect_error([&] { s.add_box({{0, 0, 1}, {1, -1, 1}}, {}); }, ErrorCode::kInvalidArgument, "half sizes");
  expect_error([&] { s.add_cylinder({{0, 0, 1}, 0.1f, 0.0f}, {}); }, ErrorCode::kInvalidArgument, "cylinder");
  expect_error([&] { s.add_sphere({{0, 0, 1}, 0.1f}, {{}, {}, 0.0f}); }, ErrorCode::kInvalidArgument, "period");
  expect_error([&] { s.surface_normal(99, {}); }, ErrorCode::kOutOfRange, "surface 99");
}

TEST(SyntheticRenderer, DepthOfAWallFacingTheCameraIsItsDistance) {
  SyntheticScene s({-2, -2, 0}, {2, 2, 3});
  const SyntheticRenderer r(s, exact_options());
  Frame f;
  RenderedSurface truth;
  r.render(look_at({0, 0, 1.5f}, {1, 0, 1.5f}), 0, f, nullptr, &truth);
  ASSERT_EQ(f.depth.width(), 640);
  ASSERT_EQ(f.color.height(), 480);
  EXPECT_EQ(f.intrinsics, kVga);
  for (int y = 0; y < 480; ++y)
    for (int x = 0; x < 640; ++x) {
      ASSERT_NEAR(f.depth(x, y), 2.0f, 2e-6f) << x << "," << y;
      ASSERT_EQ(truth.surface(x, y), 1);  // the +x wall
    }
}

TEST(SyntheticRenderer, DepthEqualsTheAnalyticRaySphereDistance) {
  SyntheticScene s({-5, -5, -5}, {5, 5, 5});
  const Vec3f c{3.0f, 0.2f, -0.1f};
  const double radius = 0.8;
  const int32_t id = s.add_sphere({c, static_cast<float>(radius)}, {});
  const SyntheticRenderer r(s, exact_options());
  const Pose pose = look_at({0, 0, 0}, {1, 0, 0});
  Frame f;
  RenderedSurface truth;
  r.render(pose, 0, f, nullptr, &truth);
  size_t hits = 0;
  for (int y = 0; y < 480; ++y)
    for (int x = 0; x < 640; ++x) {
      // Closed form in double: camera ray with z = 1 against the sphere.
      const double dx = (x - kVga.cx) / kVga.fx, dy = (y - kVga.cy) / kVga.fy;
      double d[3];
      for (int i = 0; i < 3; ++i) d[i] = pose.rotation(i, 0) * dx + pose.rotation(i, 1) * dy + pose.rotation(i, 2);
      const double a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
      const double b = -(d[0] * c.x + d[1] * c.y + d[2] * c.z);
      const double cc = double(c.x) * c.x + double(c.y) * c.y + double(c.z) * c.z - radius * radius;
      const double disc = b * b - a * cc;
      if (disc < 0) {
        ASSERT_NE(truth.surface(x, y), id);
        continue;
      }
      const double z = (-b - std::sqrt(disc)) / a;
      if (disc < 1e-6) continue;  // grazing the silhouette: float and double may disagree
      ++hits;
      ASSERT_EQ(truth.surface(x, y), id) << x << "," << y;
      ASSERT_NEAR(f.depth(x, y), z, 2e-6 * z) << x << "," << y;
    }
  EXPECT_GT(hits, 30000u);
}

TEST(SyntheticRenderer, EveryDepthLiesOnTheSurfaceWithNothingInFront) {
  const SyntheticScene scene = SyntheticScene::default_room();
  const SyntheticRenderer r(scene, exact_options());
  CameraPath path;
  size_t checked = 0, surface_mismatch = 0;
  for (double t : {0.0, 7.0, 19.0}) {
    const Pose pose = path.pose_at(t);
    Frame f;
    RenderedSurface truth;
    r.render(pose, 0, f, nullptr, &truth);
    for (int y = 1; y < 480; y += 7)
      for (int x = 2; x < 640; x += 7) {
        const float z = f.depth(x, y);
        ASSERT_GT(z, 0.0f);
        const Vec3f p = world_point(pose, kVga, x, y, z);
        // On the surface: the exact SDF vanishes there (float rounding of p only).
        ASSERT_NEAR(scene.signed_distance(p), 0.0f, 2e-6f * z + 1e-6f) << x << "," << y;
        // Nothing in front: sphere tracing from the camera reaches p without touching a surface.
        const Vec3f dir = normalized(p - pose.translation);
        const float range = norm(p - pose.translation);
        float s = 0.0f;
        for (int it = 0; it < 2000 && s < range - 1e-3f; ++it) {
          const float d = scene.signed_distance(pose.translation + dir * s);
          ASSERT_GT(d, 0.0f) << "surface in front of pixel " << x << "," << y;
          if (d < 2e-4f) break;  // grazing a surface that does not block the ray: step over it
          s += d;
        }
        const Vec3f n = truth.normal(x, y);
        const Vec3f expected_n = scene.surface_normal(truth.surface(x, y), p);
        ASSERT_NEAR(norm(n - expected_n), 0.0f, 1e-3f) << x << "," << y;
        surface_mismatch += scene.nearest_surface(p).surface != truth.surface(x, y);
        // The colour is the surface's, which color_at() reproduces from the position alone.
        const Rgb8 c = f.color(x, y);
        const Rgb8 e = scene.surface_color(truth.surface(x, y), p, n);
        ASSERT_EQ(c, e);
        ++checked;
      }
  }
  EXPECT_GT(checked, 15000u);
  // Only at edges and contacts can two surfaces be equally near.
  EXPECT_LT(surface_mismatch, checked / 200);
}

TEST(SyntheticRenderer, ParallelRenderingIsIdentical) {
  const SyntheticScene scene = SyntheticScene::default_room();
  RenderOptions o = exact_options();
  o.noise = DepthNoise::kinect(7);
  const SyntheticRenderer r(scene, o);
  ThreadPool pool(3);
  const Pose pose = CameraPath{}.pose_at(3.0);
  Frame a, b;
  r.render(pose, 5, a);
  r.render(pose, 5, b, &pool);
  EXPECT_EQ(a.depth, b.depth);
  EXPECT_EQ(a.color, b.color);
}

TEST(SyntheticRenderer, NegativeFyFlipsTheImageAndProjectsCorrectly) {
  const SyntheticScene scene = SyntheticScene::default_room();
  const Intrinsics icl{640, 480, 481.20f, -480.00f, 319.5f, 239.5f};
  const Intrinsics flipped{640, 480, 481.20f, 480.00f, 319.5f, 239.5f};
  const Pose pose = CameraPath{}.pose_at(2.0);
  Frame neg, pos;
  RenderedSurface truth;
  SyntheticRenderer(scene, exact_options(icl)).render(pose, 0, neg, nullptr, &truth);
  SyntheticRenderer(scene, exact_options(flipped)).render(pose, 0, pos);
  // With cy = (h - 1) / 2, negating fy mirrors the rows exactly.
  for (int y = 0; y < 480; ++y)
    for (int x = 0; x < 640; ++x) ASSERT_EQ(neg.depth(x, y), pos.depth(x, 479 - y));
  // Unprojecting with the negative-fy intrinsics lands on the surface, and
  // projecting those points gives the pixel back.
  for (int y = 3; y < 480; y += 31)
    for (int x = 5; x < 640; x += 29) {
      const float z = neg.depth(x, y);
      const Vec3f p = world_point(pose, icl, x, y, z);
      ASSERT_NEAR(scene.signed_distance(p), 0.0f, 1e-5f);
      const Vec2f uv = icl.project(pose.inverse() * p);
      ASSERT_NEAR(uv.x, x, 1e-3f);
      ASSERT_NEAR(uv.y, y, 1e-3f);
    }
  // A world point above the camera's optical axis appears in the lower half (v > cy) with fy < 0.
  const Vec3f up_in_world = pose * Vec3f{0, -0.5f, 2.0f};  // camera y is down: -y is up
  const Vec2f uv = icl.project(pose.inverse() * up_in_world);
  EXPECT_GT(uv.y, icl.cy);
}

// A flat wall at distance d straight ahead fills the image.
struct WallView {
  SyntheticScene scene{{-10, -10, -10}, {0, 10, 10}};
  Pose pose;
  explicit WallView(float d) { pose = look_at({-d, 0, 0}, {0, 0, 0}); }
};

TEST(DepthNoise, AxialSigmaMatchesTheModel) {
  for (float d : {1.0f, 2.5f, 4.0f}) {
    WallView view(d);
    RenderOptions o = exact_options();
    o.noise.enabled = true;
    o.noise.disparity_steps = 0;
    o.noise.seed = 99;
    Frame f;
    SyntheticRenderer(view.scene, o).render(view.pose, 0, f);
    double sum = 0, sum_sq = 0;
    const size_t n = f.depth.pixel_count();
    for (float z : f.depth.pixels()) {
      ASSERT_GT(z, 0.0f);
      sum += z - d;
      sum_sq += (z - d) * (z - d);
    }
    const double mean = sum / n, sigma = std::sqrt(sum_sq / n - mean * mean);
    const double expected = o.noise.sigma(d);
    EXPECT_NEAR(sigma, expected, 0.01 * expected) << d;
    EXPECT_NEAR(mean, 0.0, 4 * expected / std::sqrt(double(n))) << d;
  }
}

TEST(DepthNoise, DisparityIsQuantised) {
  WallView view(3.0f);
  RenderOptions o = exact_options();
  o.noise.enabled = true;
  o.noise.sigma_base = 0.01f;  // spread the depths over many disparity steps
  o.noise.sigma_quadratic = 0.0f;
  Frame f;
  SyntheticRenderer(view.scene, o).render(view.pose, 0, f);
  const double bf = 0.075 * 525.0;
  std::vector<long> steps;
  for (float z : f.depth.pixels()) {
    const double disparity_steps = bf / z * 8.0;
    ASSERT_NEAR(disparity_steps, std::round(disparity_steps), 2e-3) << z;
    steps.push_back(std::lround(disparity_steps));
  }
  std::sort(steps.begin(), steps.end());
  steps.erase(std::unique(steps.begin(), steps.end()), steps.end());
  EXPECT_GT(steps.size(), 3u);  // noise spans several steps
  EXPECT_LT(steps.size(), 40u);
}

TEST(DepthNoise, GrazingAnglesAndRandomDropoutsMakeHoles) {
  const SyntheticScene scene = SyntheticScene::default_room();
  RenderOptions o = exact_options();
  o.noise.enabled = true;
  o.noise.sigma_base = o.noise.sigma_quadratic = 0.0f;
  o.noise.disparity_steps = 0;
  o.noise.grazing_angle_deg = 70.0f;
  const Pose pose = look_at({-2.0f, 0.0f, 0.8f}, {2.0f, 0.3f, 0.3f});  // shallow view over the floor
  Frame f;
  RenderedSurface truth;
  SyntheticRenderer(scene, o).render(pose, 0, f, nullptr, &truth);
  const float cos_limit = std::cos(70.0f * 3.14159265f / 180.0f);
  size_t holes = 0;
  for (int y = 0; y < 480; ++y)
    for (int x = 0; x < 640; ++x) {
      const Vec3f dir = normalized(pose.rotation * kVga.unproject(float(x), float(y), 1.0f));
      const float cos_view = -dot(truth.normal(x, y), dir);
      if (cos_view < cos_limit - 1e-4f) {
        ASSERT_EQ(f.depth(x, y), 0.0f);
        ++holes;
      } else if (cos_view > cos_limit + 1e-4f) {
        ASSERT_GT(f.depth(x, y), 0.0f);
      }
    }
  EXPECT_GT(holes, 1000u);

  WallView view(2.0f);
  o.noise.grazing_angle_deg = 90.0f;
  o.noise.dropout_probability = 0.1f;
  SyntheticRenderer(view.scene, o).render(view.pose, 0, f);
  const double fraction = 1.0 - double(f.valid_depth_count()) / double(f.depth.pixel_count());
  EXPECT_NEAR(fraction, 0.1, 0.003);
}

TEST(DepthNoise, IsDeterministicBySeedAndFrame) {
  WallView view(2.0f);
  RenderOptions o = exact_options({160, 120, 130, 130, 79.5f, 59.5f});
  o.noise = DepthNoise::kinect(1);
  Frame a, b, c, d;
  SyntheticRenderer(view.scene, o).render(view.pose, 4, a);
  SyntheticRenderer(view.scene, o).render(view.pose, 4, b);
  SyntheticRenderer(view.scene, o).render(view.pose, 5, c);
  o.noise.seed = 2;
  SyntheticRenderer(view.scene, o).render(view.pose, 4, d);
  EXPECT_EQ(a.depth, b.depth);
  EXPECT_NE(a.depth, c.depth);
  EXPECT_NE(a.depth, d.depth);
}

TEST(DepthNoise, RangeAndParameterChecks) {
  WallView view(3.0f);
  RenderOptions o = exact_options();
  o.max_depth = 2.5f;
  Frame f;
  SyntheticRenderer(view.scene, o).render(view.pose, 0, f);
  EXPECT_EQ(f.valid_depth_count(), 0u);
  o.max_depth = 1e9f;
  o.render_color = false;
  SyntheticRenderer(view.scene, o).render(view.pose, 0, f);
  EXPECT_EQ(f.valid_depth_count(), f.depth.pixel_count());
  EXPECT_FALSE(f.has_color());
  o.noise.dropout_probability = 2.0f;
  expect_error([&] { SyntheticRenderer(view.scene, o); }, ErrorCode::kInvalidArgument, "dropout_probability");
  o = exact_options({0, 0, 1, 1, 0, 0});
  expect_error([&] { SyntheticRenderer(view.scene, o); }, ErrorCode::kInvalidArgument, "intrinsics");
}

TEST(SyntheticScene, SignedDistanceIsTheDistanceToTheSampledSurface) {
  // In free space the SDF is exact: no surface sample is nearer than it, and one
  // lies within it plus the sampling resolution.
  const SyntheticScene scene = SyntheticScene::default_room();
  const float spacing = 0.02f;
  const auto samples = scene.sample_surface(spacing);
  std::mt19937 rng(17);
  std::uniform_real_distribution<float> ux(-3, 3), uy(-2.5f, 2.5f), uz(0, 2.8f);
  int tested = 0;
  while (tested < 40) {
    const Vec3f p{ux(rng), uy(rng), uz(rng)};
    const float d = scene.signed_distance(p);
    if (d <= 0.0f) continue;
    float nearest = 1e9f;
    for (const auto& s : samples) nearest = std::min(nearest, norm(s.position - p));
    ASSERT_GE(nearest, d - 1e-5f) << p.x << " " << p.y << " " << p.z;
    ASSERT_LE(nearest, d + spacing) << p.x << " " << p.y << " " << p.z;
    ++tested;
  }
}

TEST(SyntheticScene, SurfaceSamplesAreOnTheVisibleSurface) {
  const SyntheticScene scene = SyntheticScene::default_room();
  const float spacing = 0.02f;
  const auto samples = scene.sample_surface(spacing);
  // Room area 2 * (6 * 5 + 6 * 2.8 + 5 * 2.8) = 121.6 m^2 minus what objects cover, plus the objects.
  EXPECT_GT(samples.size(), size_t(115.0 / (spacing * spacing)));
  EXPECT_LT(samples.size(), size_t(140.0 / (spacing * spacing)));
  for (const auto& s : samples) {
    ASSERT_NEAR(scene.signed_distance(s.position), 0.0f, 2e-6f);
    ASSERT_NEAR(norm(s.normal), 1.0f, 1e-5f);
    // Just in front of a visible sample is free space, just behind it is not
    // (samples within 0.1 mm of another solid are left out, so 0.05 mm is safe).
    ASSERT_GT(scene.signed_distance(s.position + s.normal * 5e-5f), 0.0f);
    ASSERT_LT(scene.signed_distance(s.position - s.normal * 5e-5f), 0.0f);
    ASSERT_EQ(s.color, scene.color_at(s.position));
  }
}

TEST(SyntheticScene, ColoursVaryAlongEverySurface) {
  const SyntheticScene scene = SyntheticScene::default_room();
  const auto samples = scene.sample_surface(0.05f);
  std::vector<int> lo(scene.surface_count(), 255), hi(scene.surface_count(), 0);
  for (const auto& s : samples) {
    const int32_t id = scene.nearest_surface(s.position + s.normal * 1e-4f).surface;
    const int lum = (s.color.r + s.color.g + s.color.b) / 3;
    lo[id] = std::min(lo[id], lum);
    hi[id] = std::max(hi[id], lum);
  }
  for (int32_t id = 0; id < scene.surface_count(); ++id) EXPECT_GT(hi[id] - lo[id], 15) << "surface " << id;
}

TEST(SyntheticSequence, PathIsSmoothClearAndAtTheRequestedSpeed) {
  SyntheticOptions o;
  o.frames = 600;
  o.path.speed = 0.4f;
  const SyntheticSequence seq(o);
  EXPECT_EQ(seq.size(), 600u);
  double length = 0;
  for (size_t i = 1; i < seq.size(); ++i) {
    const Pose a = seq.pose(i - 1), b = seq.pose(i);
    const float step = norm(b.translation - a.translation);
    length += step;
    EXPECT_LT(step, 0.4f / 30.0f * 1.5f);
    const Mat3f rel = a.rotation.transposed() * b.rotation;
    EXPECT_LT(rotation_angle(rel), 0.02) << i;  // under 0.6 rad/s
    EXPECT_GT(seq.scene().signed_distance(b.translation), 0.3f);
  }
  EXPECT_NEAR(length / (599.0 / 30.0), 0.4, 0.08);
  // Rotations stay orthonormal.
  const Mat3f r = seq.pose(123).rotation;
  const Mat3f rtr = r.transposed() * r;
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(rtr.m[i], Mat3f::identity().m[i], 1e-6f);
  EXPECT_NEAR(seq.timestamp(30), 1.0, 1e-12);
  const auto traj = seq.trajectory();
  EXPECT_EQ(traj.size(), 600u);
  EXPECT_EQ(traj[7].pose.translation, seq.pose(7).translation);
}

TEST(SyntheticSequence, FramesCarryTheirGroundTruth) {
  SyntheticOptions o;
  o.frames = 3;
  o.render.intrinsics = {160, 120, 131.25f, 131.25f, 79.5f, 59.5f};
  o.start_time = 10.0;
  const SyntheticSequence seq(o);
  const Frame f = seq.render(2);
  EXPECT_EQ(f.index, 2);
  EXPECT_NEAR(f.timestamp, 10.0 + 2 / 30.0, 1e-12);
  ASSERT_TRUE(f.ground_truth);
  EXPECT_EQ(f.ground_truth->translation, seq.pose(2).translation);
  EXPECT_EQ(f.valid_depth_count(), f.depth.pixel_count());
  expect_error([&] { seq.render(3); }, ErrorCode::kOutOfRange, "synthetic frame 3");
}

TEST(SyntheticSequence, IsAFrameSource) {
  SyntheticOptions o;
  o.frames = 5;
  o.render.intrinsics = {80, 60, 65.0f, 65.0f, 39.5f, 29.5f};
  o.render.noise = DepthNoise::kinect(4);
  const SyntheticSequence seq(o);
  const FrameSource& source = seq;
  ThreadPool pool(3);
  const std::vector<Frame> all = source.read_all(pool);
  ASSERT_EQ(all.size(), 5u);
  EXPECT_EQ(source.intrinsics(), o.render.intrinsics);
  for (size_t i = 0; i < all.size(); ++i) {
    const Frame one = seq.render(i, &pool);
    EXPECT_EQ(all[i].depth, one.depth);
    EXPECT_EQ(all[i].color, one.color);
    EXPECT_EQ(all[i].index, one.index);
  }
}

TEST(SyntheticSequence, RefusesAPathThroughAnObject) {
  SyntheticScene scene = SyntheticScene::default_room();
  const Vec3f on_path = CameraPath{}.pose_at(1.0).translation;
  scene.add_sphere({on_path, 0.1f}, {});
  SyntheticOptions o;
  o.frames = 60;
  expect_error([&] { SyntheticSequence(o, std::move(scene)); }, ErrorCode::kInvalidArgument, "camera path");
  o.fps = 0;
  expect_error([&] { SyntheticSequence(o, SyntheticScene::default_room()); }, ErrorCode::kInvalidArgument, "fps");
}

}  // namespace
}  // namespace slamcast::dataset
