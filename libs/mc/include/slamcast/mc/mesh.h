#pragma once
// Triangle meshes from MC blocks (the viewer's meshing, no interpolation) and from TSDF blocks
// (classic interpolated Marching Cubes, to measure what dropping the interpolation costs).
//
// MC-block meshing (what the paper's exploration client builds): every cube with a case emits
// the triangles of the case table (tables.h) with vertices at the midpoints of the cut edges.
// Vertices are shared between the cubes of one voxel block (one vertex per cut lattice edge);
// a vertex's colour is the rounded mean of the colours of the block's cubes that use it. Each
// block is meshed on its own: a vertex on a block face exists once in each block that uses it,
// at bit-identical coordinates, so meshes of neighbouring blocks join without cracks.
//
// World coordinates: voxel centres on the lattice (global voxel coordinate * voxel_size), as in
// slamcast/core/voxel.h. Triangles are counter-clockwise seen from free space (tsdf > 0).

#include <cstddef>
#include <cstdint>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/math.h"
#include "slamcast/core/voxel.h"
#include "slamcast/mc/convert.h"

namespace slamcast::mc {

struct Mesh {
  std::vector<Vec3f> positions;
  std::vector<Rgb8> colours;      // one per position
  std::vector<uint32_t> indices;  // three per triangle

  size_t vertex_count() const { return positions.size(); }
  size_t triangle_count() const { return indices.size() / 3; }
  bool empty() const { return indices.empty(); }
  void clear();
  // Appends another mesh (its indices shifted past this mesh's vertices).
  void append(const Mesh& other);
};

// Appends the triangles of one MC block at `key`.
void append_mc_block_mesh(BlockKey key, const McBlock& block, float voxel_size, Mesh& mesh);

// Appends the interpolated Marching Cubes mesh of the TSDF block n.blocks[0] at `key`: the same
// cases and triangles as convert_block + append_mc_block_mesh, with each vertex placed at the
// linear zero crossing of its edge and its colour interpolated between the edge's voxels.
void append_tsdf_block_mesh(BlockKey key, const TsdfNeighbourhood& n, float voxel_size, Mesh& mesh);

// Number of triangles an MC block yields (for statistics; no mesh is built).
size_t mc_block_triangle_count(const McBlock& block);

}  // namespace slamcast::mc
