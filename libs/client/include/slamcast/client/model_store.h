#pragma once
// The viewer's local model: the latest MC block received per key (exactly the server's MC model
// once every batch is applied), a triangle mesh per voxel block (MC-index meshing, libs/mc),
// voxel blocks grouped into mesh blocks of side^3 (paper section 4.3) for renderers that draw
// one buffer per mesh block, and ray casts against the mesh (picking, distance measurement).
//
// Thread-safe: one writer applies batches (the client's decoding thread), any number of meshing
// threads call mesh_pending(), readers (render, export, raycast) take a shared lock. Meshing
// works on copies of the blocks outside the lock and stores a mesh only when its block has not
// changed meanwhile, so writers never wait for meshing.

#include <cstddef>
#include <cstdint>
#include <deque>
#include <map>
#include <optional>
#include <shared_mutex>
#include <span>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/core/voxel.h"
#include "slamcast/mc/mesh.h"
#include "slamcast/mc/mesh_blocks.h"

namespace slamcast::client {

// An axis-aligned box in world coordinates (metres).
struct Box {
  Vec3f min;
  Vec3f max;
};

// A ray from `origin` along `direction` (any length but zero; normalized by the functions).
struct Ray {
  Vec3f origin;
  Vec3f direction;
};

struct SurfaceHit {
  Vec3f position;     // world, metres
  Vec3f normal;       // unit face normal, facing the ray's origin
  float distance = 0; // along the ray, metres
  BlockKey block;     // the voxel block whose triangle was hit
};

class ModelStore {
 public:
  // voxel_size > 0 and mesh_block_side >= 1, else Error(kInvalidArgument).
  explicit ModelStore(float voxel_size = 0.005f, int mesh_block_side = mc::kDefaultMeshBlockSide);

  // Drops every block (a fresh session) and sets the voxel size.
  void reset(float voxel_size);

  // Applies one batch as the protocol says: blocks[i] replaces the block at keys[i] (a block
  // without surface removes it), then every key in `removed` is deleted. Changed blocks are
  // queued for meshing. keys and blocks must have the same length (kInvalidArgument).
  void apply(std::span<const BlockKey> keys, std::span<const McBlock> blocks, std::span<const uint64_t> removed);

  // Meshes up to max_blocks queued blocks (a meshing thread's step); returns how many it took
  // from the queue (0: nothing to do).
  size_t mesh_pending(size_t max_blocks);
  // Blocks stored but not meshed in their current version.
  size_t unmeshed() const;

  float voxel_size() const;
  size_t block_count() const;
  // Grows by one with every applied change.
  uint64_t version() const;

  std::optional<McBlock> block(BlockKey key) const;
  // Every block, by packed key (e.g. to compare with the server's model).
  std::map<uint64_t, McBlock> blocks() const;

  // Extent of the mesh's vertices; nullopt when the model has no triangle.
  std::optional<Box> bounds() const;
  // The whole model as one mesh (mesh blocks in key order, voxel blocks in key order inside).
  mc::Mesh mesh() const;
  // Mesh blocks (keys of mesh-block coordinates) and the merged mesh of one of them.
  std::vector<BlockKey> mesh_blocks() const;
  mc::Mesh mesh_block(BlockKey mesh_block) const;
  // Mesh blocks whose geometry changed (blocks applied or meshed) since the last call, sorted.
  std::vector<BlockKey> take_changed_mesh_blocks();
  int mesh_block_side() const { return side_; }

  // The nearest surface point along the ray within max_distance (blocks not yet meshed are
  // meshed on the fly), or nullopt.
  std::optional<SurfaceHit> raycast(const Ray& ray, float max_distance = 1000.0f) const;

 private:
  struct Entry {
    McBlock block;
    mc::Mesh mesh;
    uint64_t version = 0;
    bool meshed = false;
    bool queued = false;
  };
  BlockKey mesh_block_key(BlockKey key) const { return BlockKey(mc::mesh_block_of(key.coord(), side_)); }
  void erase_locked(BlockKey key);
  // Appends the meshes of `keys` (existing entries) to `out`, in that order.
  void merge_locked(std::span<const BlockKey> keys, mc::Mesh& out) const;
  // The mesh of an entry, meshed into `scratch` when the stored one is outdated.
  const mc::Mesh& mesh_of(BlockKey key, const Entry& entry, mc::Mesh& scratch) const;

  mutable std::shared_mutex mutex_;
  float voxel_size_;
  int side_;
  uint64_t version_ = 0;
  uint64_t next_block_version_ = 1;
  size_t unmeshed_ = 0;
  std::unordered_map<BlockKey, Entry> entries_;
  std::unordered_map<BlockKey, std::vector<BlockKey>> members_;  // mesh block -> voxel blocks (unsorted)
  std::deque<BlockKey> mesh_queue_;
  std::unordered_set<BlockKey> changed_mesh_blocks_;
};

// Two picked surface points and their Euclidean distance (paper section 5: measuring in the
// reconstruction).
struct Measurement {
  SurfaceHit a;
  SurfaceHit b;
  float distance = 0;  // metres, |a.position - b.position|
};

// Casts both rays; nullopt when either misses the model.
std::optional<Measurement> measure(const ModelStore& model, const Ray& a, const Ray& b, float max_distance = 1000.0f);

// The ray through pixel (u, v) of a camera (pose camera-to-world; u right, v down, (0, 0) the
// centre of the top-left pixel).
Ray pixel_ray(const Pose& camera_to_world, const Intrinsics& intrinsics, float u, float v);

}  // namespace slamcast::client
