#pragma once
// Block sources for the codec and meshing benchmarks (and for training the mc-compact priors):
// a TSDF block model from
//   synthetic          the analytic room of slamcast/mc/sdf_sampler.h;
//   7scenes:DIR        RGB-D frames of a 7-Scenes folder fused with their poses by libs/fusion
//                      (the reconstruction service's pipeline, CPU backend; needs OpenCV);
//   batches:FILE       TSDF block batches back to back (e.g. recorded by the reconstruction
//                      service, or written by --save).
// A fused model is cached as a batch file, so repeated runs do not fuse again.

#include <filesystem>
#include <string>
#include <unordered_map>

#include "slamcast/core/block_key.h"
#include "slamcast/core/voxel.h"

namespace slamcast::bench {

struct BlockModel {
  std::string description;
  float voxel_size = 0.005f;
  std::unordered_map<BlockKey, TsdfBlock> tsdf;
};

struct SourceOptions {
  float voxel_size = 0.005f;
  float truncation = 0.06f;        // metres, the reconstruction service's default
  int frame_step = 1;              // 7-Scenes: use every n-th frame
  int max_frames = 300;
  std::filesystem::path cache_dir;  // where fused models are cached (empty: no cache)
};

// Parses SPEC ("synthetic", "7scenes:DIR", "batches:FILE") and loads or builds the model.
BlockModel load_block_model(const std::string& spec, const SourceOptions& options);

// Writes the model as tsdf-shuffle-zstd batches of at most 4096 blocks.
void save_block_model(const BlockModel& model, const std::filesystem::path& file);

// The default 7-Scenes folder: $SLAMCAST_DATA_DIR/7scenes-300, else ../shared/data beside the
// source tree; empty when it does not exist.
std::filesystem::path default_seven_scenes_dir();

}  // namespace slamcast::bench
