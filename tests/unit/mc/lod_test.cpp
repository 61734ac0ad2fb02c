#include "slamcast/mc/lod.h"

#include <gtest/gtest.h>

#include "slamcast/core/error.h"
#include "slamcast/mc/convert.h"
#include "slamcast/mc/mesh.h"
#include "test_blocks.h"

namespace slamcast::mc {
namespace {

TEST(Lod, OnePointPerSurfaceVoxelAtTheCentroidOfItsVertices) {
  McBlock block;
  block.at(1, 2, 3) = McVoxel{1, 10, 20, 30};  // vertices at +0.5 along x, y and z of the voxel
  PointCloud points;
  append_lod_points(BlockKey(1, 0, 0), block, 0.1f, 0, points);
  ASSERT_EQ(points.size(), 1u);
  EXPECT_NEAR(points.positions[0].x, (8 + 1 + 1.0f / 6) * 0.1f, 1e-5f);
  EXPECT_NEAR(points.positions[0].y, (2 + 1.0f / 6) * 0.1f, 1e-5f);
  EXPECT_NEAR(points.positions[0].z, (3 + 1.0f / 6) * 0.1f, 1e-5f);
  EXPECT_EQ(points.colours[0], (Rgb8{10, 20, 30}));
}

TEST(Lod, GroupsOf8And64VoxelsAverageTheirSurfaceVoxels) {
  McBlock block;
  block.at(0, 0, 0) = McVoxel{1, 10, 0, 0};
  block.at(1, 1, 1) = McVoxel{1, 21, 0, 0};   // same 2^3 group as (0,0,0)
  block.at(2, 0, 0) = McVoxel{1, 100, 0, 0};  // next 2^3 group, same 4^3 group
  block.at(7, 7, 7) = McVoxel{1, 0, 0, 200};  // last group of every level
  const size_t want_count[3] = {4, 3, 2};
  for (int level = 0; level < kLodLevels; ++level) {
    PointCloud points;
    append_lod_points(BlockKey(0, 0, 0), block, 1.0f, level, points);
    EXPECT_EQ(points.size(), want_count[level]) << level;
  }
  PointCloud l1, l2;
  append_lod_points(BlockKey(0, 0, 0), block, 1.0f, 1, l1);
  EXPECT_EQ(l1.colours[0].r, 16);  // (10 + 21) / 2 rounded
  EXPECT_NEAR(l1.positions[0].x, 0.5f + 1.0f / 6, 1e-5f);
  append_lod_points(BlockKey(0, 0, 0), block, 1.0f, 2, l2);
  EXPECT_EQ(l2.colours[0].r, 44);  // (10 + 21 + 100) / 3 rounded
  EXPECT_EQ(l2.colours[1], (Rgb8{0, 0, 200}));
}

TEST(Lod, CoarserLevelsHaveFewerPointsOnARealSurface) {
  SdfScene scene;
  scene.add_sphere({0, 0, 0}, 0.08f, {100, 100, 100});
  SdfSampling s;
  s.voxel_size = 0.005f;
  s.min = {-0.1f, -0.1f, -0.1f};
  s.max = {0.1f, 0.1f, 0.1f};
  const TsdfBlockMap map = sample_sdf_blocks(scene, s);
  size_t counts[3] = {};
  size_t surface_voxels = 0;
  for (const auto& [key, b] : map) {
    const McBlock mc = convert_block(key, test::map_lookup(map));
    for (const McVoxel& v : mc.voxels) surface_voxels += v.has_surface() ? 1 : 0;
    for (int level = 0; level < kLodLevels; ++level) {
      PointCloud p;
      append_lod_points(key, mc, s.voxel_size, level, p);
      counts[level] += p.size();
      for (const Vec3f& q : p.positions) EXPECT_NEAR(norm(q), 0.08f, level == 0 ? 0.005f : 0.012f);
    }
  }
  EXPECT_EQ(counts[0], surface_voxels);
  EXPECT_LT(counts[1] * 2, counts[0]);
  EXPECT_LT(counts[2] * 2, counts[1]);
}

TEST(Lod, RejectsUnknownLevels) {
  PointCloud p;
  EXPECT_THROW(append_lod_points(BlockKey(0, 0, 0), McBlock{}, 1.0f, 3, p), Error);
  EXPECT_THROW(append_lod_points(BlockKey(0, 0, 0), McBlock{}, 1.0f, -1, p), Error);
}

}  // namespace
}  // namespace slamcast::mc
