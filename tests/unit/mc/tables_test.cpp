#include "slamcast/mc/tables.h"

#include <gtest/gtest.h>

#include <random>

#include "slamcast/mc/convert.h"
#include "test_blocks.h"

namespace slamcast::mc {
namespace {

bool corner_inside(int mc_case, int corner) { return ((mc_case >> corner) & 1) != 0; }

TEST(McTables, CutEdgesAreExactlyTheEdgesWithASignChange) {
  for (int c = 0; c < 256; ++c) {
    for (int e = 0; e < 12; ++e) {
      const bool cut = corner_inside(c, kEdgeCorners[e][0]) != corner_inside(c, kEdgeCorners[e][1]);
      EXPECT_EQ(((mc_tables().cut_edges[c] >> e) & 1) != 0, cut) << "case " << c << " edge " << e;
    }
  }
}

TEST(McTables, EveryCutEdgeCarriesAVertexAndTrianglesUseOnlyCutEdges) {
  for (int c = 0; c < 256; ++c) {
    const CaseTriangles& t = mc_tables().triangles[c];
    uint16_t used = 0;
    for (int i = 0; i < 3 * t.count; ++i) {
      ASSERT_LT(t.edges[i], 12);
      used |= uint16_t(1u << t.edges[i]);
    }
    EXPECT_EQ(used, mc_tables().cut_edges[c]) << "case " << c;
    for (int i = 0; i < t.count; ++i) {
      const auto* v = &t.edges[3 * i];
      EXPECT_TRUE(v[0] != v[1] && v[1] != v[2] && v[0] != v[2]) << "degenerate triangle in case " << c;
    }
  }
  EXPECT_EQ(mc_tables().triangles[0].count, 0);
  EXPECT_EQ(mc_tables().triangles[255].count, 0);
}

TEST(McTables, CornerOffsetsFollowTheDocumentedOrder) {
  // Edges join corners that differ along exactly their axis, from the lower to the higher one.
  for (int e = 0; e < 12; ++e) {
    const int a = kEdgeCorners[e][0], b = kEdgeCorners[e][1];
    for (int d = 0; d < 3; ++d) {
      EXPECT_EQ(kCornerOffset[b][d] - kCornerOffset[a][d], d == kEdgeAxis[e] ? 1 : 0) << "edge " << e;
    }
  }
}

TEST(McTables, SingleInsideCornerTriangleFacesAwayFromIt) {
  for (int corner = 0; corner < 8; ++corner) {
    const CaseTriangles& t = mc_tables().triangles[1 << corner];
    ASSERT_EQ(t.count, 1);
    float p[3][3];
    for (int k = 0; k < 3; ++k) {
      const int e = t.edges[k];
      for (int d = 0; d < 3; ++d) {
        p[k][d] = 0.5f * (kCornerOffset[kEdgeCorners[e][0]][d] + kCornerOffset[kEdgeCorners[e][1]][d]);
      }
    }
    const float u[3] = {p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]};
    const float v[3] = {p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]};
    const float n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    // From the inside corner towards the triangle is the direction of free space.
    float out = 0;
    for (int d = 0; d < 3; ++d) out += n[d] * (p[0][d] - kCornerOffset[corner][d]);
    EXPECT_GT(out, 0.0f) << "corner " << corner;
  }
}

// Random sign fields exercise every case and every pair of neighbouring cases, ambiguous faces
// included: with the outer shell of voxels outside the surface is closed, so every mesh edge
// must be used by exactly two triangles in opposite directions.
TEST(McTables, RandomFieldsGiveClosedConsistentlyOrientedSurfaces) {
  std::mt19937 rng(42);
  for (int trial = 0; trial < 4; ++trial) {
    TsdfBlockMap map;
    for (int z = 0; z < 3; ++z)
      for (int y = 0; y < 3; ++y)
        for (int x = 0; x < 3; ++x) {
          TsdfBlock b = test::random_tsdf_block(rng, 0.0);
          for (int k = 0; k < 8; ++k)
            for (int j = 0; j < 8; ++j)
              for (int i = 0; i < 8; ++i) {
                const int gx = 8 * x + i, gy = 8 * y + j, gz = 8 * z + k;
                const bool shell = gx == 0 || gy == 0 || gz == 0 || gx == 23 || gy == 23 || gz == 23;
                if (shell) b.at(i, j, k).tsdf = 0.5f;
              }
          map.emplace(BlockKey(x, y, z), b);
        }
    const Mesh mesh = test::mesh_all_blocks(map, 0.01f);
    const test::EdgeReport r = test::check_edges(mesh);
    EXPECT_GT(r.triangles, 5000u);
    EXPECT_EQ(r.boundary, 0u);
    EXPECT_EQ(r.misoriented, 0u);
    EXPECT_EQ(r.degenerate, 0u);
    EXPECT_EQ(r.nonmanifold, 0u);
  }
}

}  // namespace
}  // namespace slamcast::mc
