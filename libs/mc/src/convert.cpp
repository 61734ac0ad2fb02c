#include "slamcast/mc/convert.h"

#include <algorithm>

namespace slamcast::mc {
namespace {

constexpr int kCorners = kBlockSide + 1;  // corner lattice points per axis

// One row of corner lattice points along x: bit x set when that corner is inside / observed.
struct CornerRows {
  uint16_t inside[kCorners][kCorners];  // [z][y]
  uint16_t observed[kCorners][kCorners];
};

void fill_rows(const TsdfNeighbourhood& n, CornerRows& rows) {
  for (int z = 0; z < kCorners; ++z) {
    for (int y = 0; y < kCorners; ++y) {
      const int yz_slot = 2 * (y >> 3) + 4 * (z >> 3);
      const TsdfBlock* low = n.blocks[yz_slot];       // x = 0..7
      const TsdfBlock* high = n.blocks[yz_slot + 1];  // x = 8 (first voxel of the +x neighbour)
      uint16_t in = 0;
      uint16_t obs = 0;
      if (low != nullptr) {
        const TsdfVoxel* row = &low->voxels[voxel_index(0, y & 7, z & 7)];
        for (int x = 0; x < kBlockSide; ++x) {
          in |= static_cast<uint16_t>(row[x].tsdf < 0.0f) << x;
          obs |= static_cast<uint16_t>(row[x].observed()) << x;
        }
      }
      if (high != nullptr) {
        const TsdfVoxel& v = high->voxels[voxel_index(0, y & 7, z & 7)];
        in |= static_cast<uint16_t>(v.tsdf < 0.0f) << kBlockSide;
        obs |= static_cast<uint16_t>(v.observed()) << kBlockSide;
      }
      rows.inside[z][y] = in;
      rows.observed[z][y] = obs;
    }
  }
}

}  // namespace

void convert_block(const TsdfNeighbourhood& n, McBlock& out) {
  const TsdfBlock* self = n.blocks[0];
  if (self == nullptr) {
    out = McBlock{};
    return;
  }
  CornerRows rows;
  fill_rows(n, rows);
  for (int z = 0; z < kBlockSide; ++z) {
    for (int y = 0; y < kBlockSide; ++y) {
      const unsigned i00 = rows.inside[z][y], i10 = rows.inside[z][y + 1];
      const unsigned i01 = rows.inside[z + 1][y], i11 = rows.inside[z + 1][y + 1];
      const unsigned o =
          rows.observed[z][y] & rows.observed[z][y + 1] & rows.observed[z + 1][y] & rows.observed[z + 1][y + 1];
      const unsigned cube_observed = o & (o >> 1);  // bit x: all eight corners of cube x observed
      McVoxel* dst = &out.voxels[voxel_index(0, y, z)];
      const TsdfVoxel* src = &self->voxels[voxel_index(0, y, z)];
      for (int x = 0; x < kBlockSide; ++x) {
        // Corner bits in the order of tables.h: 0 (x,y,z) 1 (x+1) 2 (x+1,y+1) 3 (y+1), then z+1.
        const unsigned c = ((i00 >> x) & 1) | (((i00 >> (x + 1)) & 1) << 1) | (((i10 >> (x + 1)) & 1) << 2) |
                           (((i10 >> x) & 1) << 3) | (((i01 >> x) & 1) << 4) | (((i01 >> (x + 1)) & 1) << 5) |
                           (((i11 >> (x + 1)) & 1) << 6) | (((i11 >> x) & 1) << 7);
        if (((cube_observed >> x) & 1) == 0 || c == 0 || c == 255) {
          dst[x] = McVoxel{};
        } else {
          dst[x] = McVoxel{static_cast<uint8_t>(c), src[x].r, src[x].g, src[x].b};
        }
      }
    }
  }
}

McBlock convert_block(const TsdfNeighbourhood& n) {
  McBlock out;
  convert_block(n, out);
  return out;
}

std::vector<BlockKey> affected_mc_blocks(std::span<const BlockKey> changed) {
  std::vector<BlockKey> out;
  out.reserve(changed.size() * 8);
  for (BlockKey k : changed) {
    const BlockCoord c = k.coord();
    for (int i = 0; i < 8; ++i) {
      const BlockCoord p = c - neighbour_offset(i);
      if (BlockKey::in_range(p.x, p.y, p.z)) out.emplace_back(p);
    }
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

}  // namespace slamcast::mc
