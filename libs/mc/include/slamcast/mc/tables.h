#pragma once
// Marching Cubes conventions and case tables.
//
// The cube of voxel (x, y, z) spans the voxel centres (x..x+1, y..y+1, z..z+1); it belongs to
// the block that holds voxel (x, y, z), so the cubes on a block's +x/+y/+z faces reach into the
// neighbouring blocks. Corner i of the cube is voxel (x, y, z) + kCornerOffset[i]:
//
//        7 -------- 6          corner  offset      corner  offset
//       /|         /|            0    (0,0,0)        4    (0,0,1)
//      4 -------- 5 |            1    (1,0,0)        5    (1,0,1)
//      | 3 -------|-2            2    (1,1,0)        6    (1,1,1)
//      |/         |/             3    (0,1,0)        7    (0,1,1)
//      0 -------- 1     (x to the right, y into the page, z up)
//
// Bit i of a case is set when corner i is inside (tsdf < 0), as in slamcast/core/voxel.h.
// Edge e joins corners kEdgeCorners[e][0] and kEdgeCorners[e][1], listed from the lower to the
// higher lattice point, so edge e runs from cube corner kEdgeCorners[e][0] along axis
// kEdgeAxis[e].
//
// The triangle table is derived (in tables.cpp, at compile time) from the cube's topology rather
// than typed in: on every face, the cut edges are joined by segments, and a face whose inside
// corners are diagonal (the ambiguous face) gets two segments that cut the inside corners off
// from each other. That decision depends on the face's four corners only, so two cubes that
// share a face always agree on it and the surface has no cracks. The segments close into
// polygons (one per surface sheet in the cube); each polygon is wound counter-clockwise seen
// from outside, so triangle normals (right-hand rule) point toward free space (tsdf > 0), and is
// triangulated as a fan from its first vertex.

#include <array>
#include <cstdint>

namespace slamcast::mc {

inline constexpr int kCornerOffset[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                                            {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
inline constexpr int kEdgeCorners[12][2] = {{0, 1}, {1, 2}, {3, 2}, {0, 3}, {4, 5}, {5, 6},
                                            {7, 6}, {4, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
inline constexpr int kEdgeAxis[12] = {0, 1, 0, 1, 0, 1, 0, 1, 2, 2, 2, 2};

// The most triangles any case produces.
inline constexpr int kMaxCaseTriangles = 5;

struct CaseTriangles {
  uint8_t count = 0;                          // triangles
  uint8_t edges[3 * kMaxCaseTriangles] = {};  // edge ids, three per triangle
};

struct McTables {
  std::array<uint16_t, 256> cut_edges{};  // bit e set when edge e has a sign change
  std::array<CaseTriangles, 256> triangles{};
};

// The tables, computed once at compile time.
const McTables& mc_tables();

// Lattice point (in voxels, relative to the cube's voxel) where edge e starts.
constexpr std::array<int, 3> edge_origin(int e) {
  const int c = kEdgeCorners[e][0];
  return {kCornerOffset[c][0], kCornerOffset[c][1], kCornerOffset[c][2]};
}

}  // namespace slamcast::mc
