#include "block_source.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <iterator>
#include <unordered_set>
#include <vector>

#include "slamcast/codec/block_batch.h"
#include "slamcast/core/error.h"
#include "slamcast/core/math.h"
#include "slamcast/core/thread_pool.h"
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

std::filesystem::path default_seven_scenes_dir() {
  std::filesystem::path dir;
  if (const char* env = std::getenv("SLAMCAST_DATA_DIR")) {
    dir = std::filesystem::path(env) / "7scenes-300";
  } else {
    dir = std::filesystem::path(SLAMCAST_SOURCE_DIR) / ".." / "shared" / "data" / "7scenes-300";
  }
  return std::filesystem::exists(dir) ? dir : std::filesystem::path();
}

void save_block_model(const BlockModel& model, const std::filesystem::path& file) {
  std::vector<BlockKey> keys;
  std::vector<TsdfBlock> blocks;
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw Error(ErrorCode::kInvalidArgument, "cannot write " + file.string());
  auto flush = [&] {
    const auto bytes =
        codec::encode_tsdf_batch(codec::CodecId::kTsdfShuffleZstd, keys, blocks, {3, codec::BatchLayout::kWholeBatch});
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    keys.clear();
    blocks.clear();
  };
  for (const auto& [key, block] : model.tsdf) {
    keys.push_back(key);
    blocks.push_back(block);
    if (keys.size() == 4096) flush();
  }
  if (!keys.empty()) flush();
  if (!out) throw Error(ErrorCode::kUnavailable, "writing " + file.string() + " failed");
}

BlockModel load_block_model(const std::string& spec, const SourceOptions& o) {
  if (spec == "synthetic") return synthetic_model(o);
  if (spec.rfind("batches:", 0) == 0) return load_batches(spec.substr(8), o.voxel_size);
  if (spec.rfind("7scenes", 0) == 0) {
    std::filesystem::path dir = spec.size() > 8 ? std::filesystem::path(spec.substr(8)) : default_seven_scenes_dir();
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
