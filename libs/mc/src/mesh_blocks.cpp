#include "slamcast/mc/mesh_blocks.h"

#include <algorithm>

#include "slamcast/core/error.h"

namespace slamcast::mc {
namespace {

int32_t floor_div(int32_t a, int32_t b) {
  const int32_t q = a / b;
  return (a % b != 0 && (a < 0) != (b < 0)) ? q - 1 : q;
}

bool has_surface(const McBlock& block) {
  for (const McVoxel& v : block.voxels) {
    if (v.has_surface()) return true;
  }
  return false;
}

}  // namespace

BlockCoord mesh_block_of(BlockCoord block, int side) {
  return {floor_div(block.x, side), floor_div(block.y, side), floor_div(block.z, side)};
}

MeshBlockMap::MeshBlockMap(float voxel_size, int side) : voxel_size_(voxel_size), side_(side) {
  require(voxel_size > 0.0f, ErrorCode::kInvalidArgument, "voxel size must be positive");
  require(side >= 1, ErrorCode::kInvalidArgument, "mesh block side must be at least 1");
}

void MeshBlockMap::invalidate(BlockKey mesh_block, Group& group) {
  changed_.insert(mesh_block);
  group.mesh_valid = false;
  group.points_valid.fill(false);
}

void MeshBlockMap::update(BlockKey key, const McBlock& block) {
  if (!has_surface(block)) {
    erase(key);
    return;
  }
  const BlockKey mb(mesh_block_of(key.coord(), side_));
  Group& group = groups_[mb];
  auto [it, inserted] = group.blocks.try_emplace(key, block);
  if (inserted) {
    ++voxel_blocks_;
  } else {
    if (it->second == block) return;
    it->second = block;
  }
  invalidate(mb, group);
}

void MeshBlockMap::erase(BlockKey key) {
  const BlockKey mb(mesh_block_of(key.coord(), side_));
  auto g = groups_.find(mb);
  if (g == groups_.end() || g->second.blocks.erase(key) == 0) return;
  --voxel_blocks_;
  invalidate(mb, g->second);
  if (g->second.blocks.empty()) groups_.erase(g);
}

void MeshBlockMap::clear() {
  for (const auto& [mb, group] : groups_) changed_.insert(mb);
  groups_.clear();
  voxel_blocks_ = 0;
}

std::vector<BlockKey> MeshBlockMap::take_changed() {
  std::vector<BlockKey> out(changed_.begin(), changed_.end());
  changed_.clear();
  std::sort(out.begin(), out.end());
  return out;
}

void MeshBlockMap::build_mesh(Group& group) const {
  group.mesh.clear();
  for (const auto& [key, block] : group.blocks) append_mc_block_mesh(key, block, voxel_size_, group.mesh);
  group.mesh_valid = true;
}

void MeshBlockMap::rebuild(ThreadPool& pool) {
  std::vector<Group*> outdated;
  for (auto& [mb, group] : groups_) {
    if (!group.mesh_valid) outdated.push_back(&group);
  }
  pool.parallel_for(0, outdated.size(), 1, [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) build_mesh(*outdated[i]);
  });
}

const Mesh& MeshBlockMap::mesh(BlockKey mesh_block) {
  auto g = groups_.find(mesh_block);
  if (g == groups_.end()) return empty_mesh_;
  if (!g->second.mesh_valid) build_mesh(g->second);
  return g->second.mesh;
}

const PointCloud& MeshBlockMap::points(BlockKey mesh_block, int level) {
  require(level >= 0 && level < kLodLevels, ErrorCode::kInvalidArgument, "LoD level must be 0, 1 or 2");
  auto g = groups_.find(mesh_block);
  if (g == groups_.end()) return empty_points_;
  Group& group = g->second;
  if (!group.points_valid[level]) {
    PointCloud& p = group.points[level];
    p.clear();
    for (const auto& [key, block] : group.blocks) append_lod_points(key, block, voxel_size_, level, p);
    group.points_valid[level] = true;
  }
  return group.points[level];
}

std::vector<BlockKey> MeshBlockMap::mesh_blocks() const {
  std::vector<BlockKey> out;
  out.reserve(groups_.size());
  for (const auto& [mb, group] : groups_) out.push_back(mb);
  std::sort(out.begin(), out.end());
  return out;
}

Mesh MeshBlockMap::merged_mesh() {
  Mesh out;
  for (BlockKey mb : mesh_blocks()) out.append(mesh(mb));
  return out;
}

const McBlock* MeshBlockMap::find(BlockKey key) const {
  auto g = groups_.find(BlockKey(mesh_block_of(key.coord(), side_)));
  if (g == groups_.end()) return nullptr;
  auto it = g->second.blocks.find(key);
  return it == g->second.blocks.end() ? nullptr : &it->second;
}

}  // namespace slamcast::mc
