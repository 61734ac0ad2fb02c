#pragma once
// TSDF block -> Marching-Cubes block conversion (the model server's step of paper section 4.2).
//
// The MC voxel (x, y, z) of a block holds the case of the cube of voxel (x, y, z) (corner order
// in tables.h) and the colour of TSDF voxel (x, y, z); cases 0 and 255 are stored as all-zero
// voxels. A cube with an unobserved corner (weight 0, or a neighbouring block that does not
// exist) has case 0. The cubes on a block's +x/+y/+z faces read voxels of the neighbouring
// blocks, so converting a block needs it and its seven neighbours in positive direction, and a
// changed TSDF block changes its own MC block and those of its seven neighbours in negative
// direction (affected_mc_blocks).

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/hd.h"
#include "slamcast/core/voxel.h"

namespace slamcast::mc {

// Case of one cube from its corners in the order of tables.h.
SLAMCAST_HD inline uint8_t cube_case(const TsdfVoxel* const corners[8]) {
  unsigned c = 0;
  for (int i = 0; i < 8; ++i) {
    if (!corners[i]->observed()) return 0;
    if (corners[i]->tsdf < 0.0f) c |= 1u << i;
  }
  return c == 255 ? 0 : static_cast<uint8_t>(c);
}

// The TSDF blocks one MC block depends on: blocks[dx + 2*dy + 4*dz] is the block at
// key + (dx, dy, dz), dx, dy, dz in {0, 1}; nullptr where the block does not exist.
struct TsdfNeighbourhood {
  std::array<const TsdfBlock*, 8> blocks{};
};

// Offset of neighbourhood slot i (0..7).
constexpr BlockCoord neighbour_offset(int i) { return {i & 1, (i >> 1) & 1, (i >> 2) & 1}; }

// Gathers the neighbourhood of `key` from lookup(BlockKey) -> const TsdfBlock* (nullptr when
// absent). Neighbours beyond the key range count as absent.
template <class Lookup>
TsdfNeighbourhood gather_neighbourhood(BlockKey key, Lookup&& lookup) {
  TsdfNeighbourhood n;
  const BlockCoord c = key.coord();
  for (int i = 0; i < 8; ++i) {
    const BlockCoord p = c + neighbour_offset(i);
    n.blocks[i] = BlockKey::in_range(p.x, p.y, p.z) ? lookup(BlockKey(p)) : nullptr;
  }
  return n;
}

// Converts the block n.blocks[0]; an absent block gives an all-zero MC block.
void convert_block(const TsdfNeighbourhood& n, McBlock& out);
McBlock convert_block(const TsdfNeighbourhood& n);

// Converts the block at `key` with its neighbours taken from lookup (see gather_neighbourhood).
template <class Lookup>
McBlock convert_block(BlockKey key, Lookup&& lookup) {
  return convert_block(gather_neighbourhood(key, lookup));
}

// The MC blocks to recompute after the TSDF blocks `changed` changed: each key and its seven
// neighbours in negative direction (those inside the key range), sorted and without duplicates.
// Keys whose TSDF block does not exist convert to empty MC blocks; callers that keep only
// existing blocks drop them.
std::vector<BlockKey> affected_mc_blocks(std::span<const BlockKey> changed);

}  // namespace slamcast::mc
