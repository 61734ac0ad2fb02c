#include "slamcast/mc/mesh.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "slamcast/mc/convert.h"
#include "test_blocks.h"

namespace slamcast::mc {
namespace {

constexpr float kVoxel = 0.004f;

SdfSampling small_region(float half = 0.12f) {
  SdfSampling s;
  s.voxel_size = kVoxel;
  s.truncation = 4 * kVoxel;
  s.min = {-half, -half, -half};
  s.max = {half, half, half};
  s.tsdf_noise = 0.0f;
  return s;
}

TEST(McMesh, SphereAcrossManyBlocksIsWatertightAndFacesOutward) {
  SdfScene scene;
  const Vec3f centre{0.011f, -0.007f, 0.003f};
  const float radius = 0.07f;
  scene.add_sphere(centre, radius, {180, 60, 60});
  const TsdfBlockMap map = sample_sdf_blocks(scene, small_region());
  const Mesh mesh = test::mesh_all_blocks(map, kVoxel);
  const test::EdgeReport r = test::check_edges(mesh);
  EXPECT_GT(r.triangles, 10000u);
  EXPECT_EQ(r.boundary, 0u);
  EXPECT_EQ(r.misoriented, 0u);
  EXPECT_EQ(r.nonmanifold, 0u);
  EXPECT_EQ(r.degenerate, 0u);

  size_t inward = 0;
  for (size_t t = 0; t < mesh.indices.size(); t += 3) {
    const Vec3f& a = mesh.positions[mesh.indices[t]];
    const Vec3f& b = mesh.positions[mesh.indices[t + 1]];
    const Vec3f& c = mesh.positions[mesh.indices[t + 2]];
    const Vec3f n = cross(b - a, c - a);
    if (dot(n, (a + b + c) / 3.0f - centre) <= 0.0f) ++inward;
    // Midpoint vertices are at most half a voxel (along the edge) from the surface.
    EXPECT_LE(std::fabs(norm(a - centre) - radius), 0.5f * kVoxel * 1.01f + 1e-6f);
  }
  EXPECT_EQ(inward, 0u);
}

TEST(McMesh, BoxAndPlaneCrossingBlockFacesJoinWithoutCracks) {
  SdfScene scene;
  scene.add_box({0.0f, 0.0f, 0.0f}, {0.05f, 0.031f, 0.043f}, {30, 90, 200});
  scene.add_sphere({0.05f, 0.03f, 0.04f}, 0.03f, {90, 200, 30});
  const TsdfBlockMap map = sample_sdf_blocks(scene, small_region());
  const test::EdgeReport r = test::check_edges(test::mesh_all_blocks(map, kVoxel));
  EXPECT_GT(r.triangles, 5000u);
  EXPECT_EQ(r.boundary, 0u);
  EXPECT_EQ(r.misoriented, 0u);
  EXPECT_EQ(r.nonmanifold, 0u);
}

TEST(McMesh, OpenSurfaceEndsOnlyWhereTheModelEnds) {
  // A tilted plane: its mesh is open, and the open edges lie on the border of the sampled
  // region, never on a block face inside it.
  SdfScene scene;
  scene.add_plane({0.3f, 0.2f, 1.0f}, 0.001f, {200, 200, 200});
  SdfSampling s = small_region(0.1f);
  const TsdfBlockMap map = sample_sdf_blocks(scene, s);
  const Mesh mesh = test::mesh_all_blocks(map, kVoxel);
  ASSERT_GT(mesh.triangle_count(), 1000u);
  // Boundary vertices: used by an edge of only one triangle.
  std::map<std::pair<std::tuple<float, float, float>, std::tuple<float, float, float>>, int> uses;
  auto key = [](const Vec3f& p) { return std::tuple<float, float, float>{p.x, p.y, p.z}; };
  for (size_t t = 0; t < mesh.indices.size(); t += 3) {
    for (int k = 0; k < 3; ++k) {
      auto a = key(mesh.positions[mesh.indices[t + k]]);
      auto b = key(mesh.positions[mesh.indices[t + (k + 1) % 3]]);
      ++uses[{std::min(a, b), std::max(a, b)}];
    }
  }
  const float inner = 0.1f - 2 * kVoxel;
  for (const auto& [edge, n] : uses) {
    if (n != 1) continue;
    const auto [x, y, z] = edge.first;
    EXPECT_TRUE(std::fabs(x) > inner || std::fabs(y) > inner || std::fabs(z) > inner)
        << "crack at " << x << "," << y << "," << z;
  }
}

TEST(McMesh, VertexColourIsTheMeanOfTheCubesThatUseIt) {
  McBlock block;
  // Two neighbouring cubes along x with a cut on their shared face: case 0x0f (corners
  // 0-3 inside) in both, so they share the vertices on the face x = 1.
  block.at(0, 0, 0) = McVoxel{0x0f, 100, 0, 255};
  block.at(1, 0, 0) = McVoxel{0x0f, 201, 10, 255};
  Mesh mesh;
  append_mc_block_mesh(BlockKey(0, 0, 0), block, 1.0f, mesh);
  ASSERT_EQ(mesh.triangle_count(), 4u);
  ASSERT_EQ(mesh.vertex_count(), 6u);  // 4 per cube, 2 shared
  for (size_t i = 0; i < mesh.vertex_count(); ++i) {
    const Vec3f& p = mesh.positions[i];
    EXPECT_FLOAT_EQ(p.z, 0.5f);
    const Rgb8 want = p.x == 0.0f ? Rgb8{100, 0, 255} : p.x == 2.0f ? Rgb8{201, 10, 255} : Rgb8{151, 5, 255};
    EXPECT_EQ(mesh.colours[i], want) << p.x;
  }
}

TEST(McMesh, PositionsAreVoxelLatticeMidpointsInWorldUnits) {
  McBlock block;
  block.at(2, 3, 4) = McVoxel{1, 1, 2, 3};  // corner 0 inside: vertices on edges 0, 3, 8
  Mesh mesh;
  append_mc_block_mesh(BlockKey(-1, 2, 0), block, 0.01f, mesh);
  ASSERT_EQ(mesh.triangle_count(), 1u);
  const float gx = -8 + 2, gy = 16 + 3, gz = 4;
  const Vec3f want[3] = {{gx + 0.5f, gy, gz}, {gx, gy + 0.5f, gz}, {gx, gy, gz + 0.5f}};
  for (int k = 0; k < 3; ++k) {
    const Vec3f& p = mesh.positions[mesh.indices[k]];
    EXPECT_NEAR(p.x, want[k].x * 0.01f, 1e-6f);
    EXPECT_NEAR(p.y, want[k].y * 0.01f, 1e-6f);
    EXPECT_NEAR(p.z, want[k].z * 0.01f, 1e-6f);
  }
  EXPECT_EQ(mc_block_triangle_count(block), 1u);
}

TEST(McMesh, IndexMeshLiesWithinHalfAVoxelOfTheInterpolatedMesh) {
  SdfScene scene;
  scene.add_sphere({0.0f, 0.01f, 0.0f}, 0.06f, {200, 100, 0});
  scene.add_box({0.03f, -0.04f, 0.02f}, {0.03f, 0.03f, 0.02f}, {0, 100, 200});
  SdfSampling s = small_region();
  s.tsdf_noise = 0.05f;
  const TsdfBlockMap map = sample_sdf_blocks(scene, s);
  size_t compared = 0;
  double max_distance = 0;
  for (const auto& [key, block] : map) {
    const TsdfNeighbourhood n = gather_neighbourhood(key, test::map_lookup(map));
    Mesh index_mesh, interpolated;
    append_mc_block_mesh(key, convert_block(n), kVoxel, index_mesh);
    append_tsdf_block_mesh(key, n, kVoxel, interpolated);
    // Same cases and table: the same triangles over the same cut edges, vertex for vertex.
    ASSERT_EQ(index_mesh.indices, interpolated.indices);
    ASSERT_EQ(index_mesh.vertex_count(), interpolated.vertex_count());
    for (size_t i = 0; i < index_mesh.vertex_count(); ++i) {
      const double d = norm(index_mesh.positions[i] - interpolated.positions[i]);
      max_distance = std::max(max_distance, d);
      ++compared;
    }
  }
  EXPECT_GT(compared, 3000u);
  EXPECT_LE(max_distance, 0.5 * kVoxel * (1 + 1e-5));
  EXPECT_GT(max_distance, 0.3 * kVoxel);  // the approximation is real, not a no-op
}

TEST(McMesh, InterpolatedMeshIsWatertightAndCloseToTheSurface) {
  SdfScene scene;
  const Vec3f centre{0.0f, 0.0f, 0.0f};
  scene.add_sphere(centre, 0.05f, {200, 100, 0});
  const TsdfBlockMap map = sample_sdf_blocks(scene, small_region(0.08f));
  Mesh mesh;
  for (const auto& [key, block] : map) {
    append_tsdf_block_mesh(key, gather_neighbourhood(key, test::map_lookup(map)), kVoxel, mesh);
  }
  const test::EdgeReport r = test::check_edges(mesh);
  EXPECT_EQ(r.boundary, 0u);
  EXPECT_EQ(r.misoriented, 0u);
  for (const Vec3f& p : mesh.positions) EXPECT_NEAR(norm(p - centre), 0.05f, 0.1f * kVoxel);
}

TEST(McMesh, AppendShiftsIndices) {
  McBlock block;
  block.at(0, 0, 0) = McVoxel{1, 1, 1, 1};
  Mesh a, b;
  append_mc_block_mesh(BlockKey(0, 0, 0), block, 1.0f, a);
  append_mc_block_mesh(BlockKey(1, 0, 0), block, 1.0f, b);
  a.append(b);
  ASSERT_EQ(a.triangle_count(), 2u);
  EXPECT_EQ(a.indices[3], 3u);
  EXPECT_EQ(a.positions[a.indices[3]].x, 8.5f);
}

}  // namespace
}  // namespace slamcast::mc
