#pragma once
// mc-compact: a lossless coding of one MC block, small enough to be sent block by block.
//
// An MC block is a sheet of surface voxels through mostly empty space, and neighbouring cases
// share corners (the cases are just the signs of a 9x9x9 corner lattice). The coding uses
// that instead of a general-purpose compressor:
//   * a block without any non-zero voxel is the empty payload (0 bytes);
//   * occupancy (non-zero voxels) in two levels, 2x2x2 cells then voxels of occupied cells;
//   * per occupied voxel, only the corner signs no earlier voxel fixed (usually one to three
//     bits, each predicted from the cube's known corners; a bit forced by "the case is neither
//     0 nor 255" costs nothing);
//   * colours in the reversible YCoCg-R transform, predicted from the causal neighbour voxels,
//     residuals binarised (zero, sign, Elias-gamma magnitude) with contexts from the local
//     colour activity;
//   * every decision coded by an adaptive binary range coder whose initial probabilities were
//     trained on fused blocks (src/compact_priors.inc, made by tools/train_compact_priors), so
//     a block coded alone starts from good statistics.
// A block that breaks the MC block conventions (case 255 or a coloured case-0 voxel, or cases
// whose shared corners disagree) is stored verbatim after one flag, so every block round-trips
// bit for bit. Decoding never reads past the payload's end by more than the coder's padding and
// rejects payloads with unread trailing bytes or impossible colours (Error kInvalidArgument).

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
