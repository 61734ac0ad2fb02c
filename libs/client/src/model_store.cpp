#include "slamcast/client/model_store.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>

#include "slamcast/core/error.h"

namespace slamcast::client {
namespace {

bool has_surface(const McBlock& block) {
  for (const McVoxel& v : block.voxels) {
    if (v.has_surface()) return true;
  }
  return false;
}

// Möller-Trumbore; the ray parameter of the hit, or a negative value. MC vertices sit on a
// lattice, so rays along lattice lines meet edges and vertices exactly: the barycentric test
// has a little slack, so that rounding never lets a ray slip between two triangles.
float intersect(const Vec3f& origin, const Vec3f& dir, const Vec3f& a, const Vec3f& b, const Vec3f& c) {
  constexpr float kEpsilon = 1e-12f;
  constexpr float kSlack = 1e-5f;
  const Vec3f e1 = b - a, e2 = c - a;
  const Vec3f p = cross(dir, e2);
  const float det = dot(e1, p);
  if (std::fabs(det) < kEpsilon) return -1.0f;
  const float inv = 1.0f / det;
  const Vec3f s = origin - a;
  const float u = dot(s, p) * inv;
  if (u < -kSlack || u > 1.0f + kSlack) return -1.0f;
  const Vec3f q = cross(s, e1);
  const float v = dot(dir, q) * inv;
  if (v < -kSlack || u + v > 1.0f + kSlack) return -1.0f;
  return dot(e2, q) * inv;
}

}  // namespace

ModelStore::ModelStore(float voxel_size, int mesh_block_side) : voxel_size_(voxel_size), side_(mesh_block_side) {
  require(voxel_size > 0.0f && std::isfinite(voxel_size), ErrorCode::kInvalidArgument, "voxel size must be positive");
  require(mesh_block_side >= 1, ErrorCode::kInvalidArgument, "mesh block side must be at least 1");
}

void ModelStore::reset(float voxel_size) {
  require(voxel_size > 0.0f && std::isfinite(voxel_size), ErrorCode::kInvalidArgument, "voxel size must be positive");
  std::unique_lock lock(mutex_);
  for (const auto& [mb, members] : members_) changed_mesh_blocks_.insert(mb);
  entries_.clear();
  members_.clear();
  mesh_queue_.clear();
  unmeshed_ = 0;
  voxel_size_ = voxel_size;
  ++version_;
}

void ModelStore::erase_locked(BlockKey key) {
  const auto it = entries_.find(key);
  if (it == entries_.end()) return;
  if (!it->second.meshed) --unmeshed_;
  entries_.erase(it);
  const BlockKey mb = mesh_block_key(key);
  auto m = members_.find(mb);
  if (m != members_.end()) {
    std::erase(m->second, key);
    if (m->second.empty()) members_.erase(m);
  }
  changed_mesh_blocks_.insert(mb);
}

void ModelStore::apply(std::span<const BlockKey> keys, std::span<const McBlock> blocks, std::span<const uint64_t> removed) {
  require(keys.size() == blocks.size(), ErrorCode::kInvalidArgument, "apply: keys and blocks differ in number");
  std::unique_lock lock(mutex_);
  for (size_t i = 0; i < keys.size(); ++i) {
    const BlockKey key = keys[i];
    if (!has_surface(blocks[i])) {
      erase_locked(key);
      continue;
    }
    auto [it, inserted] = entries_.try_emplace(key);
    Entry& entry = it->second;
    if (inserted) {
      members_[mesh_block_key(key)].push_back(key);
    } else if (entry.meshed) {
      entry.meshed = false;
    } else {
      --unmeshed_;  // counted again below
    }
    entry.block = blocks[i];
    entry.version = next_block_version_++;
    ++unmeshed_;
    if (!entry.queued) {
      entry.queued = true;
      mesh_queue_.push_back(key);
    }
    changed_mesh_blocks_.insert(mesh_block_key(key));
  }
  for (uint64_t packed : removed) erase_locked(BlockKey(packed));
  ++version_;
}

size_t ModelStore::mesh_pending(size_t max_blocks) {
  struct Job {
    BlockKey key;
    uint64_t version;
    McBlock block;
    mc::Mesh mesh;
  };
  std::vector<Job> jobs;
  float voxel_size;
  size_t taken = 0;
  {
    std::unique_lock lock(mutex_);
    voxel_size = voxel_size_;
    while (taken < max_blocks && !mesh_queue_.empty()) {
      const BlockKey key = mesh_queue_.front();
      mesh_queue_.pop_front();
      ++taken;
      auto it = entries_.find(key);
      if (it == entries_.end() || !it->second.queued) continue;  // removed meanwhile
      it->second.queued = false;
      if (it->second.meshed) continue;
      jobs.push_back(Job{key, it->second.version, it->second.block, {}});
    }
  }
  if (taken == 0) return 0;
  for (Job& job : jobs) mc::append_mc_block_mesh(job.key, job.block, voxel_size, job.mesh);
  std::unique_lock lock(mutex_);
  for (Job& job : jobs) {
    auto it = entries_.find(job.key);
    // Replaced or removed meanwhile: the newer version is queued (or gone).
    if (it == entries_.end() || it->second.version != job.version || it->second.meshed) continue;
    it->second.mesh = std::move(job.mesh);
    it->second.meshed = true;
    --unmeshed_;
    changed_mesh_blocks_.insert(mesh_block_key(job.key));
  }
  ++version_;
  return taken;
}

size_t ModelStore::unmeshed() const {
  std::shared_lock lock(mutex_);
  return unmeshed_;
}

float ModelStore::voxel_size() const {
  std::shared_lock lock(mutex_);
  return voxel_size_;
}

size_t ModelStore::block_count() const {
  std::shared_lock lock(mutex_);
  return entries_.size();
}

uint64_t ModelStore::version() const {
  std::shared_lock lock(mutex_);
  return version_;
}

std::optional<McBlock> ModelStore::block(BlockKey key) const {
  std::shared_lock lock(mutex_);
  const auto it = entries_.find(key);
  if (it == entries_.end()) return std::nullopt;
  return it->second.block;
}

std::map<uint64_t, McBlock> ModelStore::blocks() const {
  std::shared_lock lock(mutex_);
  std::map<uint64_t, McBlock> out;
  for (const auto& [key, entry] : entries_) out.emplace(key.packed(), entry.block);
  return out;
}

const mc::Mesh& ModelStore::mesh_of(BlockKey key, const Entry& entry, mc::Mesh& scratch) const {
  if (entry.meshed) return entry.mesh;
  scratch.clear();
  mc::append_mc_block_mesh(key, entry.block, voxel_size_, scratch);
  return scratch;
}

std::optional<Box> ModelStore::bounds() const {
  std::shared_lock lock(mutex_);
  constexpr float kInf = std::numeric_limits<float>::infinity();
  Box box{{kInf, kInf, kInf}, {-kInf, -kInf, -kInf}};
  bool any = false;
  mc::Mesh scratch;
  for (const auto& [key, entry] : entries_) {
    const mc::Mesh& mesh = mesh_of(key, entry, scratch);
    for (const Vec3f& p : mesh.positions) {
      box.min = cwise_min(box.min, p);
      box.max = cwise_max(box.max, p);
      any = true;
    }
  }
  if (!any) return std::nullopt;
  return box;
}

std::vector<BlockKey> ModelStore::mesh_blocks() const {
  std::shared_lock lock(mutex_);
  std::vector<BlockKey> out;
  out.reserve(members_.size());
  for (const auto& [mb, members] : members_) out.push_back(mb);
  std::sort(out.begin(), out.end());
  return out;
}

void ModelStore::merge_locked(std::span<const BlockKey> keys, mc::Mesh& out) const {
  // Meshes of blocks not meshed yet are made here; totals first, so that every array grows once.
  std::vector<mc::Mesh> made;
  std::vector<const mc::Mesh*> meshes;
  meshes.reserve(keys.size());
  size_t vertices = 0, indices = 0;
  for (BlockKey key : keys) {
    const Entry& entry = entries_.at(key);
    if (!entry.meshed) {
      made.emplace_back();
      mc::append_mc_block_mesh(key, entry.block, voxel_size_, made.back());
    }
    vertices += entry.meshed ? entry.mesh.vertex_count() : made.back().vertex_count();
    indices += entry.meshed ? entry.mesh.indices.size() : made.back().indices.size();
  }
  size_t next_made = 0;
  for (BlockKey key : keys) {
    const Entry& entry = entries_.at(key);
    meshes.push_back(entry.meshed ? &entry.mesh : &made[next_made++]);
  }
  out.positions.reserve(out.positions.size() + vertices);
  out.colours.reserve(out.colours.size() + vertices);
  out.indices.reserve(out.indices.size() + indices);
  for (const mc::Mesh* m : meshes) {
    const auto offset = static_cast<uint32_t>(out.positions.size());
    out.positions.insert(out.positions.end(), m->positions.begin(), m->positions.end());
    out.colours.insert(out.colours.end(), m->colours.begin(), m->colours.end());
    for (uint32_t i : m->indices) out.indices.push_back(i + offset);
  }
}

mc::Mesh ModelStore::mesh_block(BlockKey mesh_block) const {
  std::shared_lock lock(mutex_);
  mc::Mesh out;
  const auto m = members_.find(mesh_block);
  if (m == members_.end()) return out;
  std::vector<BlockKey> keys = m->second;
  std::sort(keys.begin(), keys.end());
  merge_locked(keys, out);
  return out;
}

mc::Mesh ModelStore::mesh() const {
  std::shared_lock lock(mutex_);
  std::vector<BlockKey> groups;
  groups.reserve(members_.size());
  for (const auto& [mb, members] : members_) groups.push_back(mb);
  std::sort(groups.begin(), groups.end());
  std::vector<BlockKey> keys;
  keys.reserve(entries_.size());
  for (BlockKey mb : groups) {
    const auto& members = members_.at(mb);
    const size_t first = keys.size();
    keys.insert(keys.end(), members.begin(), members.end());
    std::sort(keys.begin() + static_cast<std::ptrdiff_t>(first), keys.end());
  }
  mc::Mesh out;
  merge_locked(keys, out);
  return out;
}

std::vector<BlockKey> ModelStore::take_changed_mesh_blocks() {
  std::unique_lock lock(mutex_);
  std::vector<BlockKey> out(changed_mesh_blocks_.begin(), changed_mesh_blocks_.end());
  changed_mesh_blocks_.clear();
  std::sort(out.begin(), out.end());
  return out;
}

std::optional<SurfaceHit> ModelStore::raycast(const Ray& ray, float max_distance) const {
  const Vec3f dir = normalized(ray.direction);
  require(norm(dir) > 0.0f, ErrorCode::kInvalidArgument, "raycast: the ray has no direction");
  std::shared_lock lock(mutex_);
  if (entries_.empty()) return std::nullopt;
  // The grid of voxel blocks: block b spans [8 b, 8 b + 8] voxel centres, which holds all of its
  // triangles, so cells are visited front to back with Amanatides-Woo and the first cell with a
  // hit holds the nearest one.
  const float cell = voxel_size_ * kBlockSide;
  BlockCoord lo{BlockKey::kMaxCoord, BlockKey::kMaxCoord, BlockKey::kMaxCoord};
  BlockCoord hi{BlockKey::kMinCoord, BlockKey::kMinCoord, BlockKey::kMinCoord};
  for (const auto& [key, entry] : entries_) {
    const BlockCoord c = key.coord();
    lo = {std::min(lo.x, c.x), std::min(lo.y, c.y), std::min(lo.z, c.z)};
    hi = {std::max(hi.x, c.x), std::max(hi.y, c.y), std::max(hi.z, c.z)};
  }
  const float o[3] = {ray.origin.x, ray.origin.y, ray.origin.z};
  const float d[3] = {dir.x, dir.y, dir.z};
  const int32_t lo_c[3] = {lo.x, lo.y, lo.z}, hi_c[3] = {hi.x, hi.y, hi.z};
  // Clip the ray to the box of all blocks.
  float t0 = 0.0f, t1 = max_distance;
  for (int a = 0; a < 3; ++a) {
    const float bmin = static_cast<float>(lo_c[a]) * cell, bmax = static_cast<float>(hi_c[a] + 1) * cell;
    if (d[a] == 0.0f) {
      if (o[a] < bmin || o[a] > bmax) return std::nullopt;
      continue;
    }
    float ta = (bmin - o[a]) / d[a], tb = (bmax - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  if (t0 > t1) return std::nullopt;
  int32_t c[3];
  int32_t step[3];
  float t_max[3], t_delta[3];
  const float start = t0 + 1e-6f * cell;
  for (int a = 0; a < 3; ++a) {
    const float p = o[a] + d[a] * start;
    c[a] = std::clamp(static_cast<int32_t>(std::floor(p / cell)), lo_c[a], hi_c[a]);
    if (d[a] > 0.0f) {
      step[a] = 1;
      t_max[a] = (static_cast<float>(c[a] + 1) * cell - o[a]) / d[a];
      t_delta[a] = cell / d[a];
    } else if (d[a] < 0.0f) {
      step[a] = -1;
      t_max[a] = (static_cast<float>(c[a]) * cell - o[a]) / d[a];
      t_delta[a] = -cell / d[a];
    } else {
      step[a] = 0;
      t_max[a] = std::numeric_limits<float>::infinity();
      t_delta[a] = std::numeric_limits<float>::infinity();
    }
  }
  mc::Mesh scratch;
  float t_enter = t0;
  while (t_enter <= t1) {
    const int axis = t_max[0] < t_max[1] ? (t_max[0] < t_max[2] ? 0 : 2) : (t_max[1] < t_max[2] ? 1 : 2);
    const float t_exit = std::min(t_max[axis], t1);
    const BlockKey key(c[0], c[1], c[2]);
    const auto it = entries_.find(key);
    if (it != entries_.end()) {
      const mc::Mesh& mesh = mesh_of(key, it->second, scratch);
      float best = std::numeric_limits<float>::infinity();
      size_t best_triangle = 0;
      for (size_t i = 0; i + 2 < mesh.indices.size(); i += 3) {
        const float t = intersect(ray.origin, dir, mesh.positions[mesh.indices[i]], mesh.positions[mesh.indices[i + 1]],
                                  mesh.positions[mesh.indices[i + 2]]);
        if (t >= 0.0f && t < best) {
          best = t;
          best_triangle = i;
        }
      }
      // A triangle on the cell's far face may be hit a hair beyond t_exit.
      if (best <= t_exit + 1e-4f * cell && best <= max_distance) {
        const Vec3f& a = mesh.positions[mesh.indices[best_triangle]];
        const Vec3f& b = mesh.positions[mesh.indices[best_triangle + 1]];
        const Vec3f& cc = mesh.positions[mesh.indices[best_triangle + 2]];
        Vec3f n = normalized(cross(b - a, cc - a));
        if (dot(n, dir) > 0.0f) n = -n;
        return SurfaceHit{ray.origin + dir * best, n, best, key};
      }
    }
    t_enter = t_max[axis];
    c[axis] += step[axis];
    if (c[axis] < lo_c[axis] || c[axis] > hi_c[axis]) break;
    t_max[axis] += t_delta[axis];
  }
  return std::nullopt;
}

std::optional<Measurement> measure(const ModelStore& model, const Ray& a, const Ray& b, float max_distance) {
  auto hit_a = model.raycast(a, max_distance);
  if (!hit_a) return std::nullopt;
  auto hit_b = model.raycast(b, max_distance);
  if (!hit_b) return std::nullopt;
  return Measurement{*hit_a, *hit_b, norm(hit_a->position - hit_b->position)};
}

Ray pixel_ray(const Pose& camera_to_world, const Intrinsics& intrinsics, float u, float v) {
  require(intrinsics.valid(), ErrorCode::kInvalidArgument, "pixel_ray: invalid intrinsics");
  const Vec3f in_camera = intrinsics.unproject(u, v, 1.0f);
  return Ray{camera_to_world.translation, camera_to_world.rotation * in_camera};
}

}  // namespace slamcast::client
