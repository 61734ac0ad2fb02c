#pragma once
// mc-compact: a lossless coding of one MC block, small enough to be sent block by block.
//
// An MC block is a sheet of surface voxels through mostly empty space, and neighbouring cases
// share corners (the cases are the signs of a 9x9x9 corner lattice). The coding uses that
// instead of a general-purpose compressor:
//   * a block without any non-zero voxel is the empty payload (0 bytes);
//   * occupancy (non-zero voxels) in two levels: 2x2x2 cells, then the voxels of occupied cells,
//     in scan order (x fastest), each predicted from its occupied face neighbours and from the
//     corners earlier voxels fixed; when a block flag says every cube with disagreeing corners
//     has a case (no unobserved corner breaks the surface), such cubes cost nothing;
//   * per occupied voxel only the corner signs no earlier voxel fixed (one to three bits on
//     average), each predicted from its cube-edge neighbours; the last one is free when the
//     others agree (the case is neither 0 nor 255);
//   * colours in the reversible YCoCg-R transform, predicted by the mean of the causal face (else
//     edge, else corner) neighbours; each residual is a symbol (zero, or magnitude class and
//     sign) of a static distribution chosen by the neighbours' luma spread and the sizes of the
//     voxel's earlier residuals, plus uniform extra bits;
//   * binary decisions with adaptive probabilities and the colour symbols share one range coder;
//     initial probabilities and the colour distributions were trained on fused 7-Scenes blocks
//     (src/compact_priors.inc, made by tools/train_compact_priors), so a block coded alone starts
//     from good statistics.
// A block that breaks the MC block conventions (case 255 or a coloured case-0 voxel, or cases
// whose shared corners disagree) is stored verbatim after one flag, so every block round-trips
// bit for bit. A corrupt payload decodes to some block or fails with Error(kInvalidArgument)
// (impossible cases or colours, unread trailing bytes); the decoder's work is bounded by the
// block size whatever the input.

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "slamcast/core/voxel.h"

namespace slamcast::codec {

void encode_mc_compact(const McBlock& block, std::vector<uint8_t>& out);
void decode_mc_compact(std::span<const uint8_t> payload, McBlock& out);

// Training support (tools/train_compact_priors). The model has binary decisions (geometry)
// with adaptive probabilities, and colour residual symbols coded with static distributions,
// one per colour context; training counts both over real blocks.
struct CompactTrainingCounts {
  std::vector<uint64_t> zeros;    // per binary slot: decisions that were 0
  std::vector<uint64_t> ones;     // and 1
  std::vector<uint64_t> symbols;  // per colour table and symbol (table-major)
};
void count_mc_compact_decisions(const McBlock& block, CompactTrainingCounts& counts);
// The generated source file (compact_priors.inc) for the counts; `comment` heads it.
std::string mc_compact_priors_source(const CompactTrainingCounts& counts, const std::string& comment);
// The untrained source: probabilities 1/2 and a generic residual distribution.
std::string mc_compact_untrained_source();
// Whether the shipped priors were trained for the current model layout.
bool mc_compact_priors_match_model();

}  // namespace slamcast::codec
