#include "slamcast/mc/convert.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <set>

#include "test_blocks.h"

namespace slamcast::mc {
namespace {

TsdfBlockMap random_model(std::mt19937& rng, double unobserved, int holes) {
  TsdfBlockMap map;
  for (int z = -1; z < 2; ++z)
    for (int y = -1; y < 2; ++y)
      for (int x = -1; x < 2; ++x) map.emplace(BlockKey(x, y, z), test::random_tsdf_block(rng, unobserved));
  // Missing blocks inside the region test absent neighbours.
  for (int i = 0; i < holes; ++i)
    map.erase(BlockKey(static_cast<int>(rng() % 3) - 1, static_cast<int>(rng() % 3) - 1, 0));
  return map;
}

TEST(Convert, MatchesThePerVoxelReferenceAcrossBlockBorders) {
  std::mt19937 rng(1);
  for (double unobserved : {0.0, 0.05, 0.5}) {
    const TsdfBlockMap map = random_model(rng, unobserved, 2);
    for (const auto& [key, block] : map) {
      const McBlock got = convert_block(key, test::map_lookup(map));
      const McBlock want = test::reference_mc_block(map, key);
      ASSERT_EQ(got, want) << "block " << key.x() << "," << key.y() << "," << key.z() << " unobserved " << unobserved;
    }
  }
}

TEST(Convert, MatchesTheReferenceOnASampledScene) {
  SdfScene scene;
  scene.add_sphere({0.02f, -0.01f, 0.03f}, 0.07f, {200, 100, 50});
  scene.add_box({-0.05f, 0.05f, -0.04f}, {0.03f, 0.02f, 0.05f}, {20, 200, 90});
  SdfSampling sampling;
  sampling.voxel_size = 0.004f;
  sampling.truncation = 0.016f;
  sampling.min = {-0.15f, -0.15f, -0.15f};
  sampling.max = {0.15f, 0.15f, 0.15f};
  const TsdfBlockMap map = sample_sdf_blocks(scene, sampling);
  ASSERT_GT(map.size(), 100u);
  size_t with_surface = 0;
  for (const auto& [key, block] : map) {
    const McBlock got = convert_block(key, test::map_lookup(map));
    ASSERT_EQ(got, test::reference_mc_block(map, key));
    with_surface += got.empty() ? 0 : 1;
  }
  EXPECT_GT(with_surface, 50u);
}

TEST(Convert, CasesZeroAnd255AndUnobservedCornersAreStoredAsZero) {
  TsdfBlock inside;
  for (TsdfVoxel& v : inside.voxels) v = TsdfVoxel{-0.5f, 3.0f, 10, 20, 30, 0};
  TsdfBlockMap map;
  for (int i = 0; i < 8; ++i) map.emplace(BlockKey(neighbour_offset(i)), inside);
  EXPECT_TRUE(convert_block(BlockKey(0, 0, 0), test::map_lookup(map)).empty());  // all 255

  for (auto& [key, block] : map)
    for (TsdfVoxel& v : block.voxels) v.tsdf = 0.5f;
  EXPECT_TRUE(convert_block(BlockKey(0, 0, 0), test::map_lookup(map)).empty());  // all 0

  // One inside voxel gives the eight cubes around it; making a corner unobserved drops them.
  map[BlockKey(0, 0, 0)].at(4, 4, 4).tsdf = -0.5f;
  McBlock mc = convert_block(BlockKey(0, 0, 0), test::map_lookup(map));
  int surface = 0;
  for (const McVoxel& v : mc.voxels) surface += v.has_surface() ? 1 : 0;
  EXPECT_EQ(surface, 8);
  EXPECT_EQ(mc.at(4, 4, 4).mc_case, 1);   // the voxel is corner 0 of its own cube
  EXPECT_EQ(mc.at(3, 3, 3).mc_case, 64);  // and corner 6 of the cube at -1,-1,-1
  EXPECT_EQ(mc.at(4, 4, 4).r, 10);
  map[BlockKey(0, 0, 0)].at(5, 5, 5).weight = 0.0f;
  mc = convert_block(BlockKey(0, 0, 0), test::map_lookup(map));
  EXPECT_EQ(mc.at(4, 4, 4), McVoxel{});
  EXPECT_EQ(mc.at(3, 3, 3).mc_case, 64);
}

TEST(Convert, MissingNeighboursLeaveTheFacingCubesEmpty) {
  std::mt19937 rng(5);
  TsdfBlockMap map;
  map.emplace(BlockKey(0, 0, 0), test::random_tsdf_block(rng, 0.0));
  const McBlock mc = convert_block(BlockKey(0, 0, 0), test::map_lookup(map));
  int surface = 0;
  for (int z = 0; z < 8; ++z)
    for (int y = 0; y < 8; ++y)
      for (int x = 0; x < 8; ++x) {
        if (x == 7 || y == 7 || z == 7) {
          EXPECT_EQ(mc.at(x, y, z), McVoxel{});
        }
        surface += mc.at(x, y, z).has_surface() ? 1 : 0;
      }
  EXPECT_GT(surface, 200);
  EXPECT_TRUE(convert_block(BlockKey(3, 3, 3), test::map_lookup(map)).empty());
}

TEST(Convert, AffectedBlocksAreTheBlockAndItsSevenNegativeNeighbours) {
  const BlockKey k(4, -2, 7);
  const std::vector<BlockKey> changed{k};
  const std::vector<BlockKey> got = affected_mc_blocks(changed);
  std::set<BlockKey> want;
  for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx) want.insert(BlockKey(4 - dx, -2 - dy, 7 - dz));
  EXPECT_EQ(std::set<BlockKey>(got.begin(), got.end()), want);
  EXPECT_TRUE(std::is_sorted(got.begin(), got.end()));

  // Overlapping neighbourhoods are merged; keys at the bottom of the range lose the
  // neighbours that would fall outside it.
  const std::vector<BlockKey> two{BlockKey(0, 0, 0), BlockKey(1, 0, 0)};
  EXPECT_EQ(affected_mc_blocks(two).size(), 12u);
  const std::vector<BlockKey> edge{BlockKey(BlockKey::kMinCoord, 0, 0)};
  EXPECT_EQ(affected_mc_blocks(edge).size(), 4u);
  EXPECT_TRUE(affected_mc_blocks({}).empty());
}

TEST(Convert, RecomputingTheAffectedBlocksAfterAChangeMatchesAFullConversion) {
  std::mt19937 rng(9);
  TsdfBlockMap map = random_model(rng, 0.02, 0);
  std::unordered_map<BlockKey, McBlock> mc;
  for (const auto& [key, block] : map) mc[key] = convert_block(key, test::map_lookup(map));

  // Change two blocks, add one and remove one, then recompute only the affected set.
  std::vector<BlockKey> changed{BlockKey(0, 0, 0), BlockKey(1, 1, -1), BlockKey(2, 0, 0), BlockKey(-1, 1, 1)};
  map[changed[0]] = test::random_tsdf_block(rng, 0.0);
  map[changed[1]] = test::random_tsdf_block(rng, 0.0);
  map[changed[2]] = test::random_tsdf_block(rng, 0.0);
  map.erase(changed[3]);
  for (BlockKey k : affected_mc_blocks(changed)) {
    if (map.count(k) != 0) {
      mc[k] = convert_block(k, test::map_lookup(map));
    } else {
      mc.erase(k);
    }
  }
  ASSERT_EQ(mc.size(), map.size());
  for (const auto& [key, block] : map) EXPECT_EQ(mc.at(key), convert_block(key, test::map_lookup(map)));
}

TEST(Convert, NeighboursBeyondTheKeyRangeCountAsAbsent) {
  std::mt19937 rng(2);
  TsdfBlockMap map;
  const BlockKey top(BlockKey::kMaxCoord, BlockKey::kMaxCoord, BlockKey::kMaxCoord);
  map.emplace(top, test::random_tsdf_block(rng, 0.0));
  // Wrapping the coordinate would find this block as the +x neighbour.
  map.emplace(BlockKey(BlockKey::kMinCoord, BlockKey::kMaxCoord, BlockKey::kMaxCoord),
              test::random_tsdf_block(rng, 0.0));
  int looked_up_missing = 0;
  const TsdfNeighbourhood n = gather_neighbourhood(top, [&](BlockKey k) -> const TsdfBlock* {
    auto it = map.find(k);
    if (it == map.end()) ++looked_up_missing;
    return it == map.end() ? nullptr : &it->second;
  });
  EXPECT_NE(n.blocks[0], nullptr);
  for (int i = 1; i < 8; ++i) EXPECT_EQ(n.blocks[i], nullptr) << i;
  EXPECT_EQ(looked_up_missing, 0);
}

}  // namespace
}  // namespace slamcast::mc
