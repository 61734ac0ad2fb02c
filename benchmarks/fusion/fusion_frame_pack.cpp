// Packs the frames of a dataset folder (7-Scenes, TUM, ICL-NUIM layouts) into a
// frame file (frame_pack.h), so that fusion_gpu_bench runs on real frames on a
// machine without image decoders, and checks the file by reading it back.
//
//   fusion_frame_pack [--dataset DIR] [--frames N] [--color-step S] [--level L] OUT
//
// Defaults: the first 100 frames of <data>/7scenes-300, colour every 4th pixel
// in each direction (colour does not change the timings; the file is 10.8 MB,
// 22.7 MB with step 2), zstd level 19. fusion_gpu_bench reads
// <bundle>/data/7scenes-100.scfp when it exists, or any file given as --source.

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "bench_frames.h"
#include "frame_pack.h"
#include "slamcast/core/error.h"
#include "slamcast/dataset/dataset.h"

namespace {

using namespace slamcast;

struct Args {
  std::filesystem::path dataset = fusion::bench::data_dir() / "7scenes-300";
  size_t frames = 100;
  uint32_t color_step = 4;
  int level = 19;
  std::filesystem::path out;
};

[[noreturn]] void usage(const char* message) {
  std::fprintf(stderr, "%s\nusage: fusion_frame_pack [--dataset DIR] [--frames N] [--color-step S] [--level L] OUT\n",
               message);
  std::exit(2);
}

Args parse(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage((k + " needs a value").c_str());
      return argv[++i];
    };
    try {
      if (k == "--dataset") a.dataset = value();
      else if (k == "--frames") a.frames = std::stoul(value());
      else if (k == "--color-step") a.color_step = static_cast<uint32_t>(std::stoul(value()));
      else if (k == "--level") a.level = std::stoi(value());
      else if (!k.empty() && k[0] == '-') usage(("unknown option " + k).c_str());
      else if (a.out.empty()) a.out = k;
      else usage("more than one output file");
    } catch (const std::logic_error&) {
      usage(("bad value for " + k).c_str());
    }
  }
  if (a.out.empty()) usage("no output file");
  if (a.frames == 0 || a.color_step == 0) usage("--frames and --color-step must be positive");
  return a;
}

// The reader's view of a frame: depth in whole millimetres, colour of the
// sample at the top-left corner of its color_step cell.
bool same_as_packed(const dataset::Frame& in, const dataset::Frame& back, uint32_t step) {
  if (!(in.intrinsics == back.intrinsics) || in.timestamp != back.timestamp) return false;
  const auto depth_in = in.depth.pixels(), depth_back = back.depth.pixels();
  for (size_t i = 0; i < depth_in.size(); ++i) {
    const float expected = std::floor(depth_in[i] * 1000.0f + 0.5f) * 0.001f;
    if (depth_in[i] > 0.0f ? std::abs(depth_back[i] - expected) > 1e-6f : depth_back[i] != 0.0f) return false;
  }
  const int s = static_cast<int>(step);
  for (int y = 0; y < in.intrinsics.height; ++y) {
    for (int x = 0; x < in.intrinsics.width; ++x) {
      if (!(back.color(x, y) == in.color(x - x % s, y - y % s))) return false;
    }
  }
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  const Args args = parse(argc, argv);
  try {
    dataset::DatasetOptions o;
    o.count = args.frames;
    const std::vector<dataset::Frame> frames = dataset::open_dataset(args.dataset, o).read_all();
    const Intrinsics& k = frames.at(0).intrinsics;
    if (k.width % static_cast<int>(args.color_step) || k.height % static_cast<int>(args.color_step)) {
      usage("--color-step must divide the image size");
    }
    if (args.out.has_parent_path()) std::filesystem::create_directories(args.out.parent_path());
    fusion::bench::write_frame_pack(args.out, frames, args.color_step, args.level);
    const std::vector<dataset::Frame> back = fusion::bench::read_frame_pack(args.out);
    bool same = back.size() == frames.size();
    for (size_t i = 0; same && i < frames.size(); ++i) same = same_as_packed(frames[i], back[i], args.color_step);
    if (!same) {
      std::fprintf(stderr, "fusion_frame_pack: %s does not read back as written\n", args.out.c_str());
      return 1;
    }
    std::printf("%zu frames of %dx%d from %s -> %s (%.1f MB, colour step %u, zstd level %d)\n", frames.size(),
                k.width, k.height, args.dataset.c_str(), args.out.c_str(),
                static_cast<double>(std::filesystem::file_size(args.out)) / 1e6, args.color_step, args.level);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fusion_frame_pack: %s\n", e.what());
    return 1;
  }
  return 0;
}
