#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <thread>

#include "slamcast/client/model_store.h"
#include "slamcast/core/error.h"
#include "slamcast/mc/convert.h"
#include "slamcast/mc/sdf_sampler.h"

namespace slamcast::client {
namespace {

constexpr float kVoxel = 0.01f;

// MC blocks of a floor (z < 0.2 solid... seen from +z) with a box on it.
std::map<uint64_t, McBlock> scene_blocks(bool with_box = true) {
  mc::SdfScene scene;
  scene.add_plane({0, 0, -1}, -0.2f, {90, 90, 100});  // solid where z > 0.2
  if (with_box) scene.add_box({0.5f, 0.5f, 0.15f}, {0.1f, 0.1f, 0.06f}, {200, 40, 40});
  mc::SdfSampling sampling;
  sampling.voxel_size = kVoxel;
  sampling.truncation = 0.04f;
  sampling.min = {0, 0, 0};
  sampling.max = {1.0f, 1.0f, 0.4f};
  const auto tsdf = mc::sample_sdf_blocks(scene, sampling);
  std::map<uint64_t, McBlock> out;
  for (const auto& [key, block] : tsdf) {
    McBlock mc = mc::convert_block(key, [&](BlockKey k) -> const TsdfBlock* {
      auto it = tsdf.find(k);
      return it == tsdf.end() ? nullptr : &it->second;
    });
    if (!mc.empty()) out.emplace(key.packed(), mc);
  }
  return out;
}

void apply_all(ModelStore& store, const std::map<uint64_t, McBlock>& blocks) {
  std::vector<BlockKey> keys;
  std::vector<McBlock> values;
  for (const auto& [k, b] : blocks) {
    keys.emplace_back(k);
    values.push_back(b);
  }
  store.apply(keys, values, {});
}

void mesh_everything(ModelStore& store) {
  while (store.mesh_pending(64) > 0) {
  }
}

TEST(ModelStore, AppliesReplacesAndRemovesLikeTheProtocolSays) {
  ModelStore store(kVoxel);
  const auto blocks = scene_blocks();
  ASSERT_GT(blocks.size(), 100u);
  apply_all(store, blocks);
  EXPECT_EQ(store.block_count(), blocks.size());
  EXPECT_EQ(store.unmeshed(), blocks.size());
  EXPECT_EQ(store.blocks(), blocks);

  // Replace one, remove one through removed keys, remove one by an empty block.
  auto it = blocks.begin();
  const BlockKey replaced(it->first);
  McBlock changed = it->second;
  for (auto& v : changed.voxels) v.r = static_cast<uint8_t>(v.r + 1);
  const BlockKey removed((++it)->first);
  const BlockKey emptied((++it)->first);
  const std::vector<BlockKey> keys{replaced, emptied};
  const std::vector<McBlock> values{changed, McBlock{}};
  const std::vector<uint64_t> removals{removed.packed(), BlockKey(9, 9, 9).packed()};  // unknown keys are ignored
  store.apply(keys, values, removals);
  EXPECT_EQ(store.block_count(), blocks.size() - 2);
  EXPECT_EQ(store.block(replaced), changed);
  EXPECT_FALSE(store.block(removed).has_value());
  EXPECT_FALSE(store.block(emptied).has_value());

  EXPECT_THROW(store.apply(keys, std::vector<McBlock>(1), {}), Error);
}

TEST(ModelStore, MeshingEqualsMeshingEachBlockAlone) {
  ModelStore store(kVoxel, 4);
  const auto blocks = scene_blocks();
  apply_all(store, blocks);
  const auto unmeshed_mesh = store.mesh();  // meshed on the fly
  mesh_everything(store);
  EXPECT_EQ(store.unmeshed(), 0u);
  const mc::Mesh mesh = store.mesh();
  EXPECT_EQ(mesh.positions, unmeshed_mesh.positions);
  EXPECT_EQ(mesh.indices, unmeshed_mesh.indices);

  size_t triangles = 0;
  for (const auto& [k, b] : blocks) {
    mc::Mesh one;
    mc::append_mc_block_mesh(BlockKey(k), b, kVoxel, one);
    triangles += one.triangle_count();
  }
  EXPECT_EQ(mesh.triangle_count(), triangles);

  // Mesh blocks of 4^3 voxel blocks partition the model.
  size_t per_group = 0;
  for (BlockKey mb : store.mesh_blocks()) per_group += store.mesh_block(mb).triangle_count();
  EXPECT_EQ(per_group, triangles);
  EXPECT_FALSE(store.take_changed_mesh_blocks().empty());
  EXPECT_TRUE(store.take_changed_mesh_blocks().empty());
}

TEST(ModelStore, MeshingThreadsAndAWriterAgree) {
  ModelStore store(kVoxel);
  const auto blocks = scene_blocks();
  std::atomic<bool> done{false};
  std::vector<std::thread> meshers;
  for (int i = 0; i < 2; ++i) {
    meshers.emplace_back([&] {
      while (!done.load()) {
        if (store.mesh_pending(16) == 0) std::this_thread::yield();
      }
    });
  }
  // The writer replaces every block a few times while the meshers run.
  for (int round = 0; round < 3; ++round) {
    for (const auto& [k, b] : blocks) {
      McBlock v = b;
      v.voxels[0].g = static_cast<uint8_t>(round);
      const BlockKey key(k);
      store.apply(std::span<const BlockKey>(&key, 1), std::span<const McBlock>(&v, 1), {});
    }
  }
  while (store.unmeshed() > 0) std::this_thread::yield();
  done = true;
  for (auto& t : meshers) t.join();
  // The stored meshes are those of the latest versions.
  ModelStore reference(kVoxel);
  apply_all(reference, store.blocks());
  EXPECT_EQ(store.mesh().positions, reference.mesh().positions);
  EXPECT_EQ(store.mesh().colours, reference.mesh().colours);
}

TEST(ModelStore, ResetDropsEverything) {
  ModelStore store(kVoxel);
  apply_all(store, scene_blocks());
  store.reset(0.02f);
  EXPECT_EQ(store.block_count(), 0u);
  EXPECT_EQ(store.unmeshed(), 0u);
  EXPECT_EQ(store.voxel_size(), 0.02f);
  EXPECT_FALSE(store.bounds().has_value());
  EXPECT_FALSE(store.raycast({{0.5f, 0.5f, -1}, {0, 0, 1}}).has_value());
  EXPECT_THROW(store.reset(0.0f), Error);
  EXPECT_THROW(ModelStore(-1.0f), Error);
}

TEST(ModelStore, BoundsAreThoseOfTheMesh) {
  ModelStore store(kVoxel);
  apply_all(store, scene_blocks());
  const auto box = store.bounds();
  ASSERT_TRUE(box.has_value());
  const mc::Mesh mesh = store.mesh();
  Vec3f lo = mesh.positions[0], hi = mesh.positions[0];
  for (const auto& p : mesh.positions) {
    lo = cwise_min(lo, p);
    hi = cwise_max(hi, p);
  }
  EXPECT_EQ(box->min, lo);
  EXPECT_EQ(box->max, hi);
  // The floor lies at z = 0.2 (within the half voxel the MC-index mesh may be off).
  EXPECT_NEAR(box->max.z, 0.2f, 0.6f * kVoxel + 0.04f);
}

TEST(ModelStore, RaycastFindsTheNearestSurface) {
  ModelStore store(kVoxel);
  apply_all(store, scene_blocks());
  // Straight down (+z) onto the floor beside the box: the floor at z = 0.2.
  auto hit = store.raycast({{0.15f, 0.15f, -0.5f}, {0, 0, 1}});
  ASSERT_TRUE(hit.has_value());
  EXPECT_NEAR(hit->position.z, 0.2f, 0.51f * kVoxel);
  EXPECT_NEAR(hit->distance, 0.7f, 0.51f * kVoxel);
  EXPECT_LT(hit->normal.z, 0.0f);  // facing the ray's origin
  // Onto the box top: its top face at z = 0.15 - 0.06 = 0.09.
  hit = store.raycast({{0.5f, 0.5f, -0.5f}, {0, 0, 2}});
  ASSERT_TRUE(hit.has_value());
  EXPECT_NEAR(hit->position.z, 0.09f, 0.51f * kVoxel);
  // A ray that starts inside the grid and one that runs parallel to an axis beside the model.
  hit = store.raycast({{0.15f, 0.15f, 0.1f}, {0, 0, 1}});
  ASSERT_TRUE(hit.has_value());
  EXPECT_NEAR(hit->position.z, 0.2f, 0.51f * kVoxel);
  // Through a mesh vertex exactly (the lattice point x = 0.85, y = 0.15), at a slant.
  hit = store.raycast({{0.4f, 0.15f, -0.6f}, {0.5625f, 0.0f, 1.0f}});
  ASSERT_TRUE(hit.has_value());
  EXPECT_NEAR(hit->position.x, 0.85f, 0.51f * kVoxel);
  EXPECT_FALSE(store.raycast({{5, 5, -1}, {0, 0, 1}}).has_value());
  EXPECT_FALSE(store.raycast({{0.15f, 0.15f, -0.5f}, {0, 0, -1}}).has_value());
  // Beyond max_distance.
  EXPECT_FALSE(store.raycast({{0.15f, 0.15f, -0.5f}, {0, 0, 1}}, 0.5f).has_value());
  EXPECT_THROW(store.raycast({{0, 0, 0}, {0, 0, 0}}), Error);
}

TEST(ModelStore, RaycastAgreesWithBruteForceOverTheWholeMesh) {
  ModelStore store(kVoxel);
  apply_all(store, scene_blocks());
  const mc::Mesh mesh = store.mesh();
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  int hits = 0;
  for (int i = 0; i < 40; ++i) {
    const Ray ray{{u(rng), u(rng), -0.3f}, {u(rng) - 0.5f, u(rng) - 0.5f, 1.0f}};
    const Vec3f dir = normalized(ray.direction);
    float best = INFINITY;
    for (size_t t = 0; t < mesh.indices.size(); t += 3) {
      const Vec3f a = mesh.positions[mesh.indices[t]], b = mesh.positions[mesh.indices[t + 1]],
                  c = mesh.positions[mesh.indices[t + 2]];
      const Vec3f e1 = b - a, e2 = c - a, p = cross(dir, e2);
      const float det = dot(e1, p);
      if (std::fabs(det) < 1e-12f) continue;
      const Vec3f s = ray.origin - a;
      const float uu = dot(s, p) / det, q_v = dot(dir, cross(s, e1)) / det;
      if (uu < 0 || uu > 1 || q_v < 0 || uu + q_v > 1) continue;
      const float t_hit = dot(e2, cross(s, e1)) / det;
      if (t_hit >= 0) best = std::min(best, t_hit);
    }
    const auto hit = store.raycast(ray);
    if (std::isinf(best)) {
      EXPECT_FALSE(hit.has_value()) << i;
    } else {
      ASSERT_TRUE(hit.has_value()) << i;
      EXPECT_NEAR(hit->distance, best, 1e-4f) << i;
      ++hits;
    }
  }
  EXPECT_GT(hits, 10);
}

TEST(ModelStore, MeasuresTheDistanceBetweenTwoPickedPoints) {
  ModelStore store(kVoxel);
  apply_all(store, scene_blocks());
  // Two points on the floor 0.5 m apart along x, picked from a camera above it.
  Pose camera;  // identity: looking along +z
  camera.translation = {0.4f, 0.15f, -0.6f};
  const Intrinsics k{640, 480, 500, 500, 319.5f, 239.5f};
  // Pixels whose rays hit the floor (depth 0.8 m) at x = 0.2 and x = 0.7... solve u = fx*x/z + cx.
  const float z = 0.2f - camera.translation.z;
  const float ua = 500 * (0.15f - 0.4f) / z + 319.5f, ub = 500 * (0.85f - 0.4f) / z + 319.5f;
  const auto m = measure(store, pixel_ray(camera, k, ua, 239.5f), pixel_ray(camera, k, ub, 239.5f));
  ASSERT_TRUE(m.has_value());
  EXPECT_NEAR(m->distance, 0.7f, kVoxel);
  EXPECT_NEAR(m->a.position.x, 0.15f, kVoxel);
  EXPECT_NEAR(m->b.position.x, 0.85f, kVoxel);
  // A pick that misses gives no measurement.
  EXPECT_FALSE(measure(store, pixel_ray(camera, k, ua, 239.5f), Ray{{0, 0, -1}, {0, 0, -1}}).has_value());
  EXPECT_THROW(pixel_ray(camera, Intrinsics{}, 0, 0), Error);
}

}  // namespace
}  // namespace slamcast::client
