#pragma once
// Block sources for the codec, meshing, client and model-server benchmarks (and for training
// the mc-compact priors): a TSDF block model from
//   synthetic          the analytic room of slamcast/mc/sdf_sampler.h;
//   7scenes[:DIR]      RGB-D frames of a 7-Scenes folder (default: seven_scenes_dir()) fused
//                      with their poses by libs/fusion (the reconstruction service's pipeline,
//                      CPU backend; needs OpenCV);
//   batches:FILE       TSDF block batches back to back (e.g. recorded by the reconstruction
//                      service, or written by save_block_model).
// A fused model is cached as a batch file, so repeated runs do not fuse again.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <unordered_map>
#include <vector>

#include "slamcast/codec/block_batch.h"
#include "slamcast/core/block_key.h"
#include "slamcast/core/voxel.h"

namespace CLI {
class App;
}

namespace slamcast::bench {

struct BlockModel {
  std::string description;
  float voxel_size = 0.005f;
  std::unordered_map<BlockKey, TsdfBlock> tsdf;

  // The block at key, nullptr where the model has none (the lookup mc::convert_block takes).
  const TsdfBlock* find(BlockKey key) const;
  // Every key in ascending order (the order a sorted stream set yields, spatially coherent).
  std::vector<BlockKey> sorted_keys() const;
};

struct SourceOptions {
  float voxel_size = 0.005f;
  float truncation = 0.06f;        // metres, the reconstruction service's default
  int frame_step = 1;              // 7-Scenes: use every n-th frame
  int max_frames = 300;
  std::filesystem::path cache_dir;  // where fused models are cached (empty: no cache)
};

// Parses SPEC ("synthetic", "7scenes[:DIR]", "batches:FILE") and loads or builds the model.
BlockModel load_block_model(const std::string& spec, const SourceOptions& options);

// "7scenes" when seven_scenes_dir() exists, else "synthetic".
std::string default_block_source();

// A block source as the benchmarks take it from the command line: the spec (default
// default_block_source()) and its options (cache: bench-cache in the build tree).
struct BlockSourceFlags {
  BlockSourceFlags();
  // Adds `name` (the spec), --voxel, --frames, --frame-step and --cache to app.
  void add_to(CLI::App& app, const std::string& name = "--source");
  BlockModel load() const { return load_block_model(spec, options); }

  std::string spec;
  SourceOptions options;
};

struct EncodedBatch {
  std::vector<uint8_t> bytes;
  uint32_t blocks = 0;
};

// The model's blocks in key order as batches of at most blocks_per_batch blocks; `edit`, when
// given, changes each block (a copy) before it is encoded.
std::vector<EncodedBatch> encode_tsdf_batches(const BlockModel& model, size_t blocks_per_batch, codec::CodecId codec_id,
                                              const codec::EncodeOptions& options,
                                              const std::function<void(TsdfBlock&)>& edit = {});

// Writes the model as tsdf-shuffle-zstd batches of at most 4096 blocks.
void save_block_model(const BlockModel& model, const std::filesystem::path& file);

}  // namespace slamcast::bench
