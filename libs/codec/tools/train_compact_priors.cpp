// Trains the initial probabilities of the mc-compact coder and writes them as the C++ source
// libs/codec/src/compact_priors.inc.
//
//   train_compact_priors --out libs/codec/src/compact_priors.inc BATCH_FILE...
//   train_compact_priors --out libs/codec/src/compact_priors.inc --uniform
//
// A batch file holds block batches back to back (any codec). TSDF batches are first gathered
// into one model and converted to MC blocks (with their neighbours), MC batches are used as
// they are. Each slot's prior is its observed frequency of 0 over all blocks. Retrain after
// changing the model layout in mc_compact.cpp (a unit test checks the slot count) or to adapt
// to other data; benchmarks/codec/make_training_blocks writes suitable batch files.

#include <cstdio>
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>
#include <unordered_map>
#include <vector>

#include "slamcast/codec/block_batch.h"
#include "slamcast/codec/mc_compact.h"
#include "slamcast/core/error.h"
#include "slamcast/mc/convert.h"

using namespace slamcast;

namespace {

std::vector<uint8_t> read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::kNotFound, "cannot open " + path);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string out_path;
    bool uniform = false;
    std::vector<std::string> inputs;
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (a == "--out" && i + 1 < argc) {
        out_path = argv[++i];
      } else if (a == "--uniform") {
        uniform = true;
      } else if (a == "--help" || a == "-h") {
        std::cout << "usage: train_compact_priors --out FILE (--uniform | BATCH_FILE...)\n";
        return 0;
      } else {
        inputs.push_back(a);
      }
    }
    if (out_path.empty() || (inputs.empty() != uniform)) {
      std::cerr << "usage: train_compact_priors --out FILE (--uniform | BATCH_FILE...)\n";
      return 2;
    }

    codec::CompactTrainingCounts counts;
    size_t mc_blocks = 0;
    std::unordered_map<BlockKey, TsdfBlock> tsdf;
    const codec::DecodeLimits limits{1u << 24};
    for (const std::string& path : inputs) {
      const std::vector<uint8_t> bytes = read_file(path);
      std::span<const uint8_t> rest(bytes);
      while (!rest.empty()) {
        const size_t n = codec::batch_extent(rest);
        const auto batch = rest.first(n);
        rest = rest.subspan(n);
        if (codec::voxel_kind(codec::read_batch_header(batch, limits).codec) == codec::VoxelKind::kTsdf) {
          codec::TsdfBatch b = codec::decode_tsdf_batch(batch, limits);
          for (size_t i = 0; i < b.keys.size(); ++i) tsdf[b.keys[i]] = b.blocks[i];
        } else {
          const codec::McBatch b = codec::decode_mc_batch(batch, limits);
          for (const McBlock& block : b.blocks) codec::count_mc_compact_decisions(block, counts);
          mc_blocks += b.blocks.size();
        }
      }
    }
    auto lookup = [&](BlockKey k) -> const TsdfBlock* {
      auto it = tsdf.find(k);
      return it == tsdf.end() ? nullptr : &it->second;
    };
    for (const auto& [key, block] : tsdf) {
      codec::count_mc_compact_decisions(mc::convert_block(key, lookup), counts);
      ++mc_blocks;
    }

    std::string source;
    if (uniform) {
      source = codec::mc_compact_untrained_source();
    } else {
      std::string comment = "// Trained on " + std::to_string(mc_blocks) + " MC blocks from:";
      for (const std::string& path : inputs) comment += " " + path.substr(path.find_last_of('/') + 1);
      source = codec::mc_compact_priors_source(counts, comment + "\n");
    }
    std::ofstream out(out_path, std::ios::trunc);
    if (!out) throw Error(ErrorCode::kInvalidArgument, "cannot write " + out_path);
    out << source;
    if (!out) throw Error(ErrorCode::kUnavailable, "writing " + out_path + " failed");
    std::cout << "trained on " << mc_blocks << " MC blocks -> " << out_path << "\n";
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "train_compact_priors: " << e.what() << "\n";
    return 1;
  }
}
