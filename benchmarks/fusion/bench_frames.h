#pragma once
// Frame sources of the fusion benchmarks: the synthetic room (rendered up
// front), a 7-Scenes folder (OpenCV readers, where available) or a packed frame
// file (frame_pack.h; what the GPU machine uses). Decoding is never timed.

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "frame_pack.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/dataset/synthetic_sequence.h"
#if SLAMCAST_BENCH_READERS
#include "slamcast/dataset/dataset.h"
#endif

namespace slamcast::fusion::bench {

inline std::filesystem::path data_dir() {
  if (const char* env = std::getenv("SLAMCAST_DATA_DIR"); env && *env) return env;
  return std::filesystem::path(SLAMCAST_SOURCE_DIR) / ".." / "shared" / "data";
}

inline std::vector<dataset::Frame> synthetic_frames(size_t count, bool noise) {
  dataset::SyntheticOptions o;
  o.frames = count;
  o.render.min_depth = 0.2f;
  o.render.max_depth = 5.0f;
  if (noise) o.render.noise = dataset::DepthNoise::kinect(3);
  const dataset::SyntheticSequence seq(o);
  std::vector<dataset::Frame> frames(count);
  for (size_t i = 0; i < count; ++i) seq.render_into(i, frames[i], &ThreadPool::shared());
  return frames;
}

// "synthetic", "7scenes" (first `count` frames of 7scenes-300) or a packed file.
inline std::vector<dataset::Frame> load_frames(const std::string& source, size_t count) {
  if (source == "synthetic") return synthetic_frames(count, true);
  if (source == "7scenes") {
#if SLAMCAST_BENCH_READERS
    dataset::DatasetOptions o;
    o.count = count;
    return dataset::open_dataset(data_dir() / "7scenes-300", o).read_all();
#else
    std::fprintf(stderr, "this build reads no image files: use a packed frame file\n");
    std::exit(2);
#endif
  }
  std::vector<dataset::Frame> frames = read_frame_pack(source);
  if (frames.size() > count) frames.resize(count);
  return frames;
}

}  // namespace slamcast::fusion::bench
