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
#include <opencv2/imgcodecs.hpp>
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
  s.truncation = o.truncation_voxels * o.voxel_size;
  s.min = mc::SdfScene::room_min();
  s.max = mc::SdfScene::room_max();
  BlockModel m;
  m.voxel_size = o.voxel_size;
  m.description = "synthetic room (analytic SDF, colour noise +-6)";
  m.tsdf = mc::sample_sdf_blocks(mc::SdfScene::room(), s);
  return m;
}

#if SLAMCAST_BENCH_HAVE_OPENCV
// Plain projective TSDF fusion of a 7-Scenes folder: blocks allocated along each ray within the
// truncation band, voxels updated with a running average (weights capped at 128), colours
// averaged within the band. Deliberately simple: the model's statistics are what matter here.
BlockModel fuse_seven_scenes(const std::filesystem::path& dir, const SourceOptions& o) {
  float k[9] = {};
  {
    std::ifstream in(dir / "camera-intrinsics.txt");
    for (float& v : k) in >> v;
    if (!in) throw Error(ErrorCode::kNotFound, "no camera-intrinsics.txt in " + dir.string());
  }
  const float fx = k[0], fy = k[4], cx = k[2], cy = k[5];
  const float vs = o.voxel_size, trunc = o.truncation_voxels * o.voxel_size, block_size = vs * kBlockSide;
  BlockModel m;
  m.voxel_size = vs;
  ThreadPool& pool = ThreadPool::shared();
  int frames = 0;
  Stopwatch watch;
  for (int f = 0; f < o.max_frames; f += o.frame_step) {
    char name[64];
    std::snprintf(name, sizeof(name), "frame-%06d", f);
    const auto base = dir / name;
    if (!std::filesystem::exists(base.string() + ".depth.png")) break;
    const cv::Mat depth = cv::imread(base.string() + ".depth.png", cv::IMREAD_UNCHANGED);
    const cv::Mat colour = cv::imread(base.string() + ".color.jpg", cv::IMREAD_COLOR);
    double pose16[16];
    {
      std::ifstream in(base.string() + ".pose.txt");
      for (double& v : pose16) in >> v;
      if (!in) throw Error(ErrorCode::kDataLoss, "bad pose file for " + std::string(name));
    }
    if (depth.type() != CV_16UC1 || colour.type() != CV_8UC3) throw Error(ErrorCode::kDataLoss, "bad images");
    const Pose cam_to_world = Pose::from_matrix4(pose16);
    const Pose world_to_cam = cam_to_world.inverse();
    auto depth_at = [&](int u, int v) {
      const uint16_t d = depth.at<uint16_t>(v, u);
      return (d == 0 || d == 65535) ? 0.0f : d * 0.001f;
    };

    std::unordered_set<BlockKey> visible;
    for (int v = 0; v < depth.rows; v += 2) {
      for (int u = 0; u < depth.cols; u += 2) {
        const float d = depth_at(u, v);
        if (d < 0.2f || d > 4.5f) continue;
        const Vec3f ray{(u - cx) / fx, (v - cy) / fy, 1.0f};
        for (float z = d - trunc;; z += 0.5f * block_size) {
          const float zz = std::min(z, d + trunc);
          const Vec3f p = cam_to_world * (ray * zz);
          visible.insert(BlockKey(static_cast<int32_t>(std::floor(p.x / block_size)),
                                  static_cast<int32_t>(std::floor(p.y / block_size)),
                                  static_cast<int32_t>(std::floor(p.z / block_size))));
          if (zz >= d + trunc) break;
        }
      }
    }
    std::vector<std::pair<BlockKey, TsdfBlock*>> blocks;
    blocks.reserve(visible.size());
    for (BlockKey key : visible) blocks.emplace_back(key, &m.tsdf[key]);

    pool.parallel_for(0, blocks.size(), 8, [&](size_t begin, size_t end) {
      for (size_t i = begin; i < end; ++i) {
        const BlockCoord b = blocks[i].first.coord();
        TsdfBlock& block = *blocks[i].second;
        for (int z = 0; z < kBlockSide; ++z)
          for (int y = 0; y < kBlockSide; ++y)
            for (int x = 0; x < kBlockSide; ++x) {
              const Vec3f world = Vec3f{float(b.x * 8 + x), float(b.y * 8 + y), float(b.z * 8 + z)} * vs;
              const Vec3f c = world_to_cam * world;
              if (c.z <= 0.1f) continue;
              const int u = static_cast<int>(std::lround(fx * c.x / c.z + cx));
              const int v = static_cast<int>(std::lround(fy * c.y / c.z + cy));
              if (u < 0 || v < 0 || u >= depth.cols || v >= depth.rows) continue;
              const float d = depth_at(u, v);
              if (d == 0.0f) continue;
              const float sdf = d - c.z;
              if (sdf < -trunc) continue;
              TsdfVoxel& vox = block.at(x, y, z);
              const float w = vox.weight;
              vox.tsdf = (vox.tsdf * w + std::min(1.0f, sdf / trunc)) / (w + 1.0f);
              if (std::fabs(sdf) < trunc) {
                const cv::Vec3b bgr = colour.at<cv::Vec3b>(v, u);
                auto avg = [w](uint8_t old, uint8_t now) {
                  return static_cast<uint8_t>(std::lround((old * w + now) / (w + 1.0f)));
                };
                vox.r = avg(vox.r, bgr[2]);
                vox.g = avg(vox.g, bgr[1]);
                vox.b = avg(vox.b, bgr[0]);
              }
              vox.weight = std::min(w + 1.0f, 128.0f);
            }
      }
    });
    ++frames;
  }
  if (frames == 0) throw Error(ErrorCode::kNotFound, "no frames in " + dir.string());
  m.description =
      "7-Scenes " + dir.filename().string() + ", " + std::to_string(frames) + " frames fused (stand-in fusion)";
  std::cerr << "fused " << frames << " frames into " << m.tsdf.size() << " blocks in " << watch.elapsed_seconds()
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
      std::snprintf(name, sizeof(name), "7scenes-%s-%.1fmm-t%.1f-s%d-n%d.scbb", dir.filename().c_str(),
                    o.voxel_size * 1000, o.truncation_voxels, o.frame_step, o.max_frames);
      cache = o.cache_dir / name;
      if (std::filesystem::exists(cache)) {
        BlockModel m = load_batches(cache, o.voxel_size);
        m.description =
            "7-Scenes " + dir.filename().string() + " (stand-in fusion, cached " + cache.filename().string() + ")";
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
