#include "slamcast/bench/block_source.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <iterator>
#include <vector>

#include <CLI/CLI.hpp>

#include "slamcast/bench/data.h"
#include "slamcast/core/error.h"
#include "slamcast/core/timer.h"
#include "slamcast/mc/sdf_sampler.h"

#if SLAMCAST_BENCH_HAVE_OPENCV
#include "slamcast/dataset/dataset.h"
#include "slamcast/fusion/pipeline.h"
#endif

namespace slamcast::bench {
namespace {

std::vector<uint8_t> read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::kNotFound, "cannot open " + path.string());
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

BlockModel load_batches(const std::filesystem::path& file, float voxel_size) {
  BlockModel m;
  m.voxel_size = voxel_size;
  m.description = "TSDF batches from " + file.filename().string();
  const std::vector<uint8_t> bytes = read_file(file);
  std::span<const uint8_t> rest(bytes);
  const codec::DecodeLimits limits{1u << 22};
  while (!rest.empty()) {
    const size_t n = codec::batch_extent(rest);
    codec::TsdfBatch b = codec::decode_tsdf_batch(rest.first(n), limits);
    for (size_t i = 0; i < b.keys.size(); ++i) m.tsdf[b.keys[i]] = b.blocks[i];
    rest = rest.subspan(n);
  }
  return m;
}

BlockModel synthetic_model(const SourceOptions& o) {
  mc::SdfSampling s;
  s.voxel_size = o.voxel_size;
  s.truncation = o.truncation;
  s.min = mc::SdfScene::room_min();
  s.max = mc::SdfScene::room_max();
  BlockModel m;
  m.voxel_size = o.voxel_size;
  m.description = "synthetic room (analytic SDF, colour noise +-6)";
  m.tsdf = mc::sample_sdf_blocks(mc::SdfScene::room(), s);
  return m;
}

#if SLAMCAST_BENCH_HAVE_OPENCV
// The 7-Scenes frames fused by the reconstruction service's own pipeline (libs/fusion, CPU
// backend, the dataset's poses), so that the codecs and meshing see the model the service streams.
BlockModel fuse_seven_scenes(const std::filesystem::path& dir, const SourceOptions& o) {
  dataset::DatasetOptions slice;
  slice.stride = static_cast<size_t>(std::max(1, o.frame_step));
  slice.count = static_cast<size_t>((std::max(1, o.max_frames) + slice.stride - 1) / slice.stride);
  const dataset::Dataset data = dataset::open_dataset(dir, slice);
  if (data.size() == 0) throw Error(ErrorCode::kNotFound, "no frames in " + dir.string());
  fusion::FusionOptions fusion_options;
  fusion_options.voxel_size = o.voxel_size;
  fusion_options.truncation = o.truncation;
  fusion::FusionPipeline pipeline(fusion_options);
  Stopwatch watch;
  dataset::Frame frame;
  for (size_t i = 0; i < data.size(); ++i) {
    data.read_into(i, frame);
    if (!frame.ground_truth) throw Error(ErrorCode::kDataLoss, "frame " + std::to_string(frame.index) + " has no pose");
    const fusion::FrameResult result = pipeline.process(frame, frame.ground_truth);
    if (!result.integrated) {
      throw Error(ErrorCode::kResourceExhausted, "frame " + std::to_string(frame.index) + " was not integrated");
    }
  }
  BlockModel m;
  m.voxel_size = o.voxel_size;
  pipeline.for_each_block([&](BlockKey key, const TsdfBlock& block) { m.tsdf.emplace(key, block); });
  m.description = "7-Scenes " + dir.filename().string() + ", " + std::to_string(data.size()) + " frames (libs/fusion)";
  std::cerr << "fused " << data.size() << " frames into " << m.tsdf.size() << " blocks in " << watch.elapsed_seconds()
            << " s\n";
  return m;
}
#endif

}  // namespace

const TsdfBlock* BlockModel::find(BlockKey key) const {
  const auto it = tsdf.find(key);
  return it == tsdf.end() ? nullptr : &it->second;
}

std::vector<BlockKey> BlockModel::sorted_keys() const {
  std::vector<BlockKey> keys;
  keys.reserve(tsdf.size());
  for (const auto& entry : tsdf) keys.push_back(entry.first);
  std::sort(keys.begin(), keys.end());
  return keys;
}

std::string default_block_source() { return seven_scenes_dir().empty() ? "synthetic" : "7scenes"; }

BlockSourceFlags::BlockSourceFlags() : spec(default_block_source()) {
  options.cache_dir = std::filesystem::path(SLAMCAST_BINARY_DIR) / "bench-cache";
}

void BlockSourceFlags::add_to(CLI::App& app, const std::string& name) {
  app.add_option(name, spec, "Block model: synthetic, 7scenes[:DIR] (fused by libs/fusion) or batches:FILE")
      ->capture_default_str();
  app.add_option("--voxel", options.voxel_size, "Voxel size in metres")->capture_default_str();
  app.add_option("--frames", options.max_frames, "7-Scenes: frames to fuse at most")->capture_default_str();
  app.add_option("--frame-step", options.frame_step, "7-Scenes: fuse every n-th frame")->capture_default_str();
  app.add_option("--cache", options.cache_dir, "Folder of cached fused models (empty: no cache)")
      ->capture_default_str();
}

std::vector<EncodedBatch> encode_tsdf_batches(const BlockModel& model, size_t blocks_per_batch, codec::CodecId codec_id,
                                              const codec::EncodeOptions& options,
                                              const std::function<void(TsdfBlock&)>& edit) {
  if (blocks_per_batch == 0) throw Error(ErrorCode::kInvalidArgument, "batches need at least one block");
  const std::vector<BlockKey> keys = model.sorted_keys();
  std::vector<EncodedBatch> batches;
  std::vector<TsdfBlock> blocks;
  for (size_t begin = 0; begin < keys.size(); begin += blocks_per_batch) {
    const std::span<const BlockKey> part =
        std::span(keys).subspan(begin, std::min(blocks_per_batch, keys.size() - begin));
    blocks.clear();
    for (BlockKey key : part) {
      blocks.push_back(model.tsdf.at(key));
      if (edit) edit(blocks.back());
    }
    batches.push_back({codec::encode_tsdf_batch(codec_id, part, blocks, options), static_cast<uint32_t>(part.size())});
  }
  return batches;
}

void save_block_model(const BlockModel& model, const std::filesystem::path& file) {
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw Error(ErrorCode::kInvalidArgument, "cannot write " + file.string());
  for (const EncodedBatch& batch :
       encode_tsdf_batches(model, 4096, codec::CodecId::kTsdfShuffleZstd, {3, codec::BatchLayout::kWholeBatch})) {
    out.write(reinterpret_cast<const char*>(batch.bytes.data()), static_cast<std::streamsize>(batch.bytes.size()));
  }
  if (!out) throw Error(ErrorCode::kUnavailable, "writing " + file.string() + " failed");
}

BlockModel load_block_model(const std::string& spec, const SourceOptions& o) {
  if (spec == "synthetic") return synthetic_model(o);
  if (spec.rfind("batches:", 0) == 0) return load_batches(spec.substr(8), o.voxel_size);
  if (spec == "7scenes" || spec.rfind("7scenes:", 0) == 0) {
    const std::filesystem::path dir = spec.size() > 8 ? std::filesystem::path(spec.substr(8)) : seven_scenes_dir();
    if (dir.empty()) throw Error(ErrorCode::kNotFound, "no 7-Scenes folder (set SLAMCAST_DATA_DIR)");
#if SLAMCAST_BENCH_HAVE_OPENCV
    std::filesystem::path cache;
    if (!o.cache_dir.empty()) {
      char name[128];
      std::snprintf(name, sizeof(name), "7scenes-%s-%.1fmm-t%.0fmm-s%d-n%d-fusion.scbb", dir.filename().c_str(),
                    o.voxel_size * 1000, o.truncation * 1000, o.frame_step, o.max_frames);
      cache = o.cache_dir / name;
      if (std::filesystem::exists(cache)) {
        BlockModel m = load_batches(cache, o.voxel_size);
        m.description =
            "7-Scenes " + dir.filename().string() + " (libs/fusion, cached " + cache.filename().string() + ")";
        return m;
      }
    }
    BlockModel m = fuse_seven_scenes(dir, o);
    if (!cache.empty()) {
      std::filesystem::create_directories(o.cache_dir);
      save_block_model(m, cache);
    }
    return m;
#else
    throw Error(ErrorCode::kFailedPrecondition, "7-Scenes source needs OpenCV");
#endif
  }
  throw Error(ErrorCode::kInvalidArgument,
              "unknown block source '" + spec + "' (synthetic, 7scenes[:DIR], batches:FILE)");
}

}  // namespace slamcast::bench
