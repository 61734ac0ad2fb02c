#include <gtest/gtest.h>

#include <cmath>

#include "slamcast/client/render.h"
#include "slamcast/core/error.h"
#include "slamcast/mc/convert.h"
#include "slamcast/mc/sdf_sampler.h"

namespace slamcast::client {
namespace {

// A closed axis-aligned box as 12 triangles.
mc::Mesh box_mesh(Vec3f lo, Vec3f hi, Rgb8 colour) {
  mc::Mesh m;
  for (int i = 0; i < 8; ++i) {
    m.positions.push_back({(i & 1) ? hi.x : lo.x, (i & 2) ? hi.y : lo.y, (i & 4) ? hi.z : lo.z});
    m.colours.push_back(colour);
  }
  const uint32_t faces[6][4] = {{0, 1, 3, 2}, {4, 6, 7, 5}, {0, 4, 5, 1}, {2, 3, 7, 6}, {0, 2, 6, 4}, {1, 5, 7, 3}};
  for (const auto& f : faces) {
    for (uint32_t i : {f[0], f[1], f[2], f[0], f[2], f[3]}) m.indices.push_back(i);
  }
  return m;
}

struct PixelBox {
  int x0 = 1 << 30, y0 = 1 << 30, x1 = -1, y1 = -1;
  size_t count = 0;
};

PixelBox non_background(const RgbImage& image, Rgb8 background) {
  PixelBox b;
  for (int y = 0; y < image.height(); ++y) {
    for (int x = 0; x < image.width(); ++x) {
      if (image(x, y) == background) continue;
      b.x0 = std::min(b.x0, x);
      b.y0 = std::min(b.y0, y);
      b.x1 = std::max(b.x1, x);
      b.y1 = std::max(b.y1, y);
      ++b.count;
    }
  }
  return b;
}

TEST(Render, DrawsTheMeshWhereItProjects) {
  const mc::Mesh mesh = box_mesh({-0.2f, -0.1f, 1.0f}, {0.2f, 0.1f, 1.4f}, {200, 100, 50});
  const Intrinsics k{320, 240, 300, 300, 159.5f, 119.5f};
  const RenderOptions options;
  const RgbImage image = render(mesh, Pose::identity(), k, {}, options);
  ASSERT_EQ(image.width(), 320);
  const PixelBox b = non_background(image, options.background);
  // The near face (z = 1.0) is the largest in the picture: u = 159.5 +- 60, v = 119.5 +- 30.
  EXPECT_NEAR(b.x0, 100, 1);
  EXPECT_NEAR(b.x1, 219, 1);
  EXPECT_NEAR(b.y0, 90, 1);
  EXPECT_NEAR(b.y1, 149, 1);
  // The near face seen head-on: full shading of its colour.
  EXPECT_NEAR(image(160, 120).r, 200, 3);
  EXPECT_NEAR(image(160, 120).g, 100, 2);
  EXPECT_NEAR(image(160, 120).b, 50, 1);
}

TEST(Render, NearerSurfacesHideFartherOnes) {
  mc::Mesh mesh = box_mesh({-0.5f, -0.5f, 3.0f}, {0.5f, 0.5f, 3.2f}, {0, 0, 255});
  mesh.append(box_mesh({-0.1f, -0.1f, 1.0f}, {0.1f, 0.1f, 1.1f}, {255, 0, 0}));
  const Intrinsics k{200, 200, 200, 200, 99.5f, 99.5f};
  const RgbImage image = render(mesh, Pose::identity(), k);
  // Shading scales colours by at most a few percent for faces seen head-on.
  EXPECT_GT(image(100, 100).r, 240);
  EXPECT_EQ(image(100, 100).b, 0);
  EXPECT_GT(image(100, 72).b, 240);  // beside the small box: the big one
  EXPECT_EQ(image(100, 72).r, 0);
}

TEST(Render, DrawsFrustaAndSkipsWhatIsBehind) {
  const Intrinsics k{200, 200, 200, 200, 99.5f, 99.5f};
  const mc::Mesh behind = box_mesh({-0.2f, -0.2f, -2.0f}, {0.2f, 0.2f, -1.0f}, {255, 255, 255});
  FrustumMarker marker;
  marker.pose = Pose::identity();
  marker.pose.translation = {0, 0, 2.0f};
  marker.intrinsics = k;
  marker.depth = 0.5f;
  const std::vector<FrustumMarker> frusta{marker};
  const RenderOptions options;
  const RgbImage image = render(behind, Pose::identity(), k, frusta, options);
  const PixelBox b = non_background(image, options.background);
  ASSERT_GT(b.count, 50u);
  for (int y = 0; y < image.height(); ++y) {
    for (int x = 0; x < image.width(); ++x) {
      const Rgb8 c = image(x, y);
      EXPECT_TRUE(c == options.background || c == marker.colour) << x << "," << y;
    }
  }
  // The frustum's far rectangle (depth 2.5, half size 0.25 m) spans u = 99.5 +- 20.
  EXPECT_NEAR(b.x0, 79, 2);
  EXPECT_NEAR(b.x1, 120, 2);
}

TEST(Render, LookAtAndOverviewFrameTheBox) {
  const Pose p = look_at({0, -1, -2}, {0, 0, 0}, {0, -1, 0});
  const Mat3f rtr = p.rotation.transposed() * p.rotation;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(rtr(i, j), i == j ? 1.0f : 0.0f, 1e-5f);
  }
  // The target is straight ahead.
  const Vec3f target_in_camera = p.inverse() * Vec3f{0, 0, 0};
  EXPECT_NEAR(target_in_camera.x, 0, 1e-5f);
  EXPECT_NEAR(target_in_camera.y, 0, 1e-5f);
  EXPECT_GT(target_in_camera.z, 0);
  // World up (-y) appears up in the picture (negative camera y).
  EXPECT_LT((p.inverse() * Vec3f{0, -1, 0}).y, 0);
  EXPECT_THROW(look_at({0, 0, 0}, {0, 0, 0}, {0, -1, 0}), Error);
  EXPECT_THROW(look_at({0, 0, 0}, {0, 1, 0}, {0, -1, 0}), Error);

  const Box box{{-1, -0.5f, 2}, {1, 0.5f, 4}};
  const Intrinsics k = intrinsics_for(320, 240, 60);
  const RgbImage image = render(box_mesh(box.min, box.max, {255, 255, 255}), overview_pose(box, k), k);
  const PixelBox b = non_background(image, RenderOptions{}.background);
  EXPECT_GT(b.x0, 0);
  EXPECT_GT(b.y0, 0);
  EXPECT_LT(b.x1, 319);
  EXPECT_LT(b.y1, 239);
  EXPECT_GT(b.count, 320u * 240u / 20);
}

TEST(Render, RejectsBadCameras) {
  EXPECT_THROW(render(mc::Mesh{}, Pose::identity(), Intrinsics{}), Error);
  EXPECT_THROW(intrinsics_for(0, 10), Error);
  EXPECT_THROW(intrinsics_for(10, 10, 180), Error);
}

}  // namespace
}  // namespace slamcast::client

namespace slamcast::client {
namespace {

// A floor whose free side is z > 0.2 (solid below), as MC blocks meshed by the store.
mc::Mesh floor_mesh() {
  mc::SdfScene scene;
  scene.add_plane({0, 0, 1}, 0.2f, {120, 120, 120});
  mc::SdfSampling sampling;
  sampling.voxel_size = 0.02f;
  sampling.truncation = 0.08f;
  sampling.min = {0, 0, 0};
  sampling.max = {1, 1, 0.4f};
  const auto tsdf = mc::sample_sdf_blocks(scene, sampling);
  ModelStore store(sampling.voxel_size);
  std::vector<BlockKey> keys;
  std::vector<McBlock> blocks;
  for (const auto& [key, block] : tsdf) {
    McBlock mc = mc::convert_block(key, [&](BlockKey k) -> const TsdfBlock* {
      auto it = tsdf.find(k);
      return it == tsdf.end() ? nullptr : &it->second;
    });
    keys.push_back(key);
    blocks.push_back(mc);
  }
  store.apply(keys, blocks, {});
  return store.mesh();
}

TEST(Render, CullsFacesSeenFromInsideTheSolid) {
  const mc::Mesh mesh = floor_mesh();
  ASSERT_GT(mesh.triangle_count(), 100u);
  const Intrinsics k = intrinsics_for(160, 120, 60);
  RenderOptions culling;
  culling.cull_back_faces = true;
  // From the free side (above, z = 1.5, looking down -z) the floor shows; from below it does not.
  const Pose above = look_at({0.5f, 0.5f, 1.5f}, {0.5f, 0.5f, 0.0f}, {0, -1, 0});
  const Pose below = look_at({0.5f, 0.5f, -1.5f}, {0.5f, 0.5f, 0.0f}, {0, -1, 0});
  auto drawn = [&](const RgbImage& image) {
    size_t n = 0;
    for (const Rgb8& p : image.pixels()) n += p == culling.background ? 0 : 1;
    return n;
  };
  EXPECT_GT(drawn(render(mesh, above, k, {}, culling)), 160u * 120u / 4);
  EXPECT_EQ(drawn(render(mesh, below, k, {}, culling)), 0u);
  EXPECT_GT(drawn(render(mesh, below, k)), 160u * 120u / 4);  // two-sided by default
}

}  // namespace
}  // namespace slamcast::client
