#pragma once
// The viewer's model: MC voxel blocks grouped into mesh blocks of side^3 voxel blocks (default
// 15^3, paper section 4.3), so a renderer draws one buffer per mesh block instead of one per
// voxel block. Each mesh block keeps its merged triangle mesh and its three point LoDs, rebuilt
// lazily after a voxel block in it changed. Not thread-safe: one owner (e.g. the client's
// update thread) calls it; rebuild() spreads the meshing over a thread pool.

#include <array>
#include <map>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/core/voxel.h"
#include "slamcast/mc/lod.h"
#include "slamcast/mc/mesh.h"

namespace slamcast::mc {

inline constexpr int kDefaultMeshBlockSide = 15;

// Mesh block that holds voxel block `block` (floor division of each coordinate by side).
BlockCoord mesh_block_of(BlockCoord block, int side = kDefaultMeshBlockSide);

class MeshBlockMap {
 public:
  // side >= 1 and voxel_size > 0, else kInvalidArgument.
  explicit MeshBlockMap(float voxel_size, int side = kDefaultMeshBlockSide);

  // Stores or replaces a voxel block; a block without surface removes it.
  void update(BlockKey key, const McBlock& block);
  void erase(BlockKey key);
  void clear();

  // Mesh blocks that changed since the last call, sorted by key (their geometry is rebuilt on
  // the next mesh()/points() or rebuild()).
  std::vector<BlockKey> take_changed();

  // Brings every outdated mesh of a mesh block up to date on `pool`.
  void rebuild(ThreadPool& pool);

  // Merged geometry of a mesh block (keyed by its mesh-block coordinate); empty when the mesh
  // block holds no surface. The reference stays valid until the next change of this map.
  const Mesh& mesh(BlockKey mesh_block);
  const PointCloud& points(BlockKey mesh_block, int level);

  // Every mesh block, and the whole model as one mesh (mesh blocks in key order).
  std::vector<BlockKey> mesh_blocks() const;
  Mesh merged_mesh();

  const McBlock* find(BlockKey key) const;
  size_t voxel_block_count() const { return voxel_blocks_; }
  float voxel_size() const { return voxel_size_; }
  int side() const { return side_; }

 private:
  struct Group {
    std::map<BlockKey, McBlock> blocks;  // ordered, so merged geometry is deterministic
    bool mesh_valid = false;
    Mesh mesh;
    std::array<bool, kLodLevels> points_valid{};
    std::array<PointCloud, kLodLevels> points;
  };
  void invalidate(BlockKey mesh_block, Group& group);
  void build_mesh(Group& group) const;

  float voxel_size_;
  int side_;
  size_t voxel_blocks_ = 0;
  std::unordered_map<BlockKey, Group> groups_;
  std::unordered_set<BlockKey> changed_;
  const Mesh empty_mesh_{};
  const PointCloud empty_points_{};
};

}  // namespace slamcast::mc
