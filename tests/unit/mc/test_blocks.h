#pragma once
// Helpers shared by the mc tests: random blocks, a direct per-voxel reference of the MC
// conversion, and a watertightness check of meshes.

#include <cstdint>
#include <random>

#include "slamcast/core/voxel.h"
#include "slamcast/mc/mesh.h"
#include "slamcast/mc/sdf_sampler.h"

namespace slamcast::mc::test {

// tsdf uniform in [-1, 1], weight 0 with probability `unobserved`, random colours.
TsdfBlock random_tsdf_block(std::mt19937& rng, double unobserved);

// Lookup callable over a block map, for gather_neighbourhood / convert_block.
inline auto map_lookup(const TsdfBlockMap& map) {
  return [&map](BlockKey k) -> const TsdfBlock* {
    auto it = map.find(k);
    return it == map.end() ? nullptr : &it->second;
  };
}

// The MC block at `key` computed voxel by voxel from global voxel coordinates, written
// independently of convert_block.
McBlock reference_mc_block(const TsdfBlockMap& map, BlockKey key);

// Converts and meshes every block of the map.
Mesh mesh_all_blocks(const TsdfBlockMap& map, float voxel_size);

struct EdgeReport {
  size_t triangles = 0;
  size_t edges = 0;
  size_t boundary = 0;     // used by one triangle
  size_t nonmanifold = 0;  // used by more than two
  size_t misoriented = 0;  // used twice in the same direction
  size_t degenerate = 0;   // triangles with repeated vertices
};

// Welds vertices by exact position and counts the edge uses of the triangles.
EdgeReport check_edges(const Mesh& mesh);

}  // namespace slamcast::mc::test
