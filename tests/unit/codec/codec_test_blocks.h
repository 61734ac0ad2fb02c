#pragma once
// Blocks for the codec tests: random TSDF and MC blocks, and blocks of a sampled scene
// converted like the model server does.

#include <random>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/voxel.h"

namespace slamcast::codec::test {

struct TsdfBlocks {
  std::vector<BlockKey> keys;
  std::vector<TsdfBlock> blocks;
};
struct McBlocks {
  std::vector<BlockKey> keys;
  std::vector<McBlock> blocks;
};

// Distinct random keys over the whole key range (some near its ends).
std::vector<BlockKey> random_keys(std::mt19937& rng, size_t n);
// Random bits in every field (also the pad byte).
TsdfBlock random_tsdf_block(std::mt19937& rng);
// Random MC blocks that keep the MC conventions but whose cases need not agree on corners.
McBlock random_mc_block(std::mt19937& rng, double surface_fraction);
// Arbitrary bytes, conventions broken.
McBlock garbage_mc_block(std::mt19937& rng);

// A sampled scene: its TSDF blocks and the MC blocks converted from them (empty ones kept).
TsdfBlocks scene_tsdf_blocks();
McBlocks scene_mc_blocks();

// Fused 7-Scenes blocks kept in tests/unit/codec/data (see its README): 27 TSDF blocks of one
// region, and 256 MC blocks with surface from all over the model.
TsdfBlocks real_tsdf_blocks();
McBlocks real_mc_blocks();

}  // namespace slamcast::codec::test
