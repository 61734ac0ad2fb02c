#include "slamcast/mc/mesh_blocks.h"

#include <gtest/gtest.h>

#include "slamcast/core/error.h"
#include "slamcast/mc/convert.h"
#include "test_blocks.h"

namespace slamcast::mc {
namespace {

TEST(MeshBlocks, MeshBlockCoordinatesUseFloorDivision) {
  EXPECT_EQ(mesh_block_of({0, 14, 15}), (BlockCoord{0, 0, 1}));
  EXPECT_EQ(mesh_block_of({-1, -15, -16}), (BlockCoord{-1, -1, -2}));
  EXPECT_EQ(mesh_block_of({7, -7, 3}, 4), (BlockCoord{1, -2, 0}));
}

struct Model {
  TsdfBlockMap tsdf;
  std::map<BlockKey, McBlock> mc;
};

Model sphere_model() {
  SdfScene scene;
  scene.add_sphere({0.01f, 0.0f, 0.0f}, 0.09f, {10, 200, 30});
  SdfSampling s;
  s.voxel_size = 0.005f;
  s.min = {-0.12f, -0.12f, -0.12f};
  s.max = {0.12f, 0.12f, 0.12f};
  Model m;
  m.tsdf = sample_sdf_blocks(scene, s);
  for (const auto& [key, b] : m.tsdf) m.mc[key] = convert_block(key, test::map_lookup(m.tsdf));
  return m;
}

TEST(MeshBlocks, MergedMeshesEqualThePerBlockMeshesGroupedByMeshBlock) {
  const Model m = sphere_model();
  MeshBlockMap map(0.005f, 2);
  for (const auto& [key, block] : m.mc) map.update(key, block);
  size_t with_surface = 0;
  for (const auto& [key, block] : m.mc) with_surface += block.empty() ? 0 : 1;
  EXPECT_EQ(map.voxel_block_count(), with_surface);

  std::map<BlockKey, Mesh> want;
  for (const auto& [key, block] : m.mc) {
    if (!block.empty()) append_mc_block_mesh(key, block, 0.005f, want[BlockKey(mesh_block_of(key.coord(), 2))]);
  }
  const std::vector<BlockKey> groups = map.mesh_blocks();
  ASSERT_EQ(groups.size(), want.size());
  ASSERT_GT(groups.size(), 8u);
  Mesh all;
  for (BlockKey g : groups) {
    const Mesh& got = map.mesh(g);
    EXPECT_EQ(got.positions, want[g].positions);
    EXPECT_EQ(got.indices, want[g].indices);
    all.append(got);
  }
  const test::EdgeReport r = test::check_edges(all);
  EXPECT_EQ(r.boundary, 0u);
  EXPECT_EQ(map.merged_mesh().triangle_count(), all.triangle_count());
}

TEST(MeshBlocks, ChangesMarkOnlyTheirMeshBlockAndRebuildOnAPoolMatchesLazyBuilds) {
  const Model m = sphere_model();
  MeshBlockMap map(0.005f);
  MeshBlockMap lazy(0.005f);
  for (const auto& [key, block] : m.mc) {
    map.update(key, block);
    lazy.update(key, block);
  }
  EXPECT_FALSE(map.take_changed().empty());
  EXPECT_TRUE(map.take_changed().empty());

  // Replace a block with surface by an empty one: it is removed, its mesh block changes.
  BlockKey victim = BlockKey::invalid();
  for (const auto& [key, block] : m.mc) {
    if (!block.empty() && key.x() >= 0) {
      victim = key;
      break;
    }
  }
  ASSERT_TRUE(victim.valid());
  ASSERT_NE(map.find(victim), nullptr);
  const size_t before = map.voxel_block_count();
  map.update(victim, McBlock{});
  lazy.erase(victim);
  EXPECT_EQ(map.find(victim), nullptr);
  EXPECT_EQ(map.voxel_block_count(), before - 1);
  const std::vector<BlockKey> changed = map.take_changed();
  ASSERT_EQ(changed.size(), 1u);
  EXPECT_EQ(changed[0], BlockKey(mesh_block_of(victim.coord())));

  // Updating with identical data changes nothing.
  map.update(victim, McBlock{});  // already absent
  const McBlock* kept = nullptr;
  BlockKey kept_key;
  for (const auto& [key, block] : m.mc) {
    if (!block.empty() && key != victim) {
      kept = &block;
      kept_key = key;
      break;
    }
  }
  map.update(kept_key, *kept);
  EXPECT_TRUE(map.take_changed().empty());

  ThreadPool pool(2);
  map.rebuild(pool);
  for (BlockKey g : lazy.mesh_blocks()) {
    EXPECT_EQ(map.mesh(g).positions, lazy.mesh(g).positions);
    EXPECT_EQ(map.mesh(g).indices, lazy.mesh(g).indices);
    for (int level = 0; level < kLodLevels; ++level) {
      EXPECT_EQ(map.points(g, level).positions, lazy.points(g, level).positions);
    }
  }
  EXPECT_TRUE(map.mesh(BlockKey(100, 100, 100)).empty());
  EXPECT_TRUE(map.points(BlockKey(100, 100, 100), 0).empty());
  EXPECT_THROW(map.points(BlockKey(0, 0, 0), 3), Error);
}

TEST(MeshBlocks, ClearReportsEveryMeshBlock) {
  const Model m = sphere_model();
  MeshBlockMap map(0.005f, 1);
  for (const auto& [key, block] : m.mc) map.update(key, block);
  map.take_changed();
  const size_t groups = map.mesh_blocks().size();
  map.clear();
  EXPECT_EQ(map.take_changed().size(), groups);
  EXPECT_EQ(map.voxel_block_count(), 0u);
  EXPECT_TRUE(map.merged_mesh().empty());
}

TEST(MeshBlocks, RejectsBadParameters) {
  EXPECT_THROW(MeshBlockMap(0.0f), Error);
  EXPECT_THROW(MeshBlockMap(0.01f, 0), Error);
}

}  // namespace
}  // namespace slamcast::mc
