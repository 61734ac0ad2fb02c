// Frames per second of the synthetic renderer and of the dataset readers.
//
//   dataset_bench [--benchmark_filter=...]
// Reader benchmarks use $SLAMCAST_DATA_DIR/7scenes-300 (default ../shared/data
// beside the checkout).

#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>

#include "slamcast/bench/data.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/dataset/synthetic_sequence.h"
#if SLAMCAST_BENCH_READERS
#include <stdlib.h>

#include "slamcast/dataset/dataset.h"
#include "slamcast/dataset/tum_writer.h"
#endif

namespace {

using namespace slamcast;
using namespace slamcast::dataset;

void count_frames(benchmark::State& state, double frames_per_iteration = 1) {
  state.counters["frames/s"] =
      benchmark::Counter(frames_per_iteration * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

// One frame per iteration, frame i % count into the same Frame: read(i, frame) renders or decodes it.
template <class Read>
void read_frames(benchmark::State& state, size_t count, Read&& read) {
  Frame frame;
  size_t i = 0;
  for (auto _ : state) {
    read(i++ % count, frame);
    benchmark::DoNotOptimize(frame.depth.data());
  }
  count_frames(state);
}

// Renders the default room along its path, 640x480; arg 0: exact depth, 1: Kinect noise.
void BM_SyntheticRender(benchmark::State& state) {
  SyntheticOptions o;
  o.frames = 300;
  if (state.range(0)) o.render.noise = DepthNoise::kinect(1);
  const SyntheticSequence seq(o);
  read_frames(state, seq.size(), [&](size_t i, Frame& frame) { seq.render_into(i, frame); });
}
BENCHMARK(BM_SyntheticRender)->Arg(0)->Arg(1)->ArgName("noise")->Unit(benchmark::kMillisecond)->UseRealTime();

// Same on a pool of all cores.
void BM_SyntheticRenderPool(benchmark::State& state) {
  SyntheticOptions o;
  o.render.noise = DepthNoise::kinect(1);
  const SyntheticSequence seq(o);
  ThreadPool& pool = ThreadPool::shared();
  read_frames(state, seq.size(), [&](size_t i, Frame& frame) { seq.render_into(i, frame, &pool); });
  state.counters["threads"] = static_cast<double>(pool.concurrency());
}
BENCHMARK(BM_SyntheticRenderPool)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DepthConversion(benchmark::State& state) {
  DepthConversion c;
  c.invalid_values = {0, 65535};
  c.max_depth = 4.0f;
  RawDepthImage raw(640, 480);
  for (size_t k = 0; k < raw.pixel_count(); ++k) raw.data()[k] = static_cast<uint16_t>(k * 7);
  DepthImage out(640, 480);
  for (auto _ : state) {
    c.to_metres(raw.pixels(), out.pixels());
    benchmark::DoNotOptimize(out.data());
  }
  count_frames(state);
}
BENCHMARK(BM_DepthConversion)->Unit(benchmark::kMicrosecond);

#if SLAMCAST_BENCH_READERS
// The 7-Scenes folder; empty, and the benchmark marked as failed, when it is missing.
std::filesystem::path seven_scenes(benchmark::State& state) {
  std::filesystem::path dir = bench::seven_scenes_dir();
  if (dir.empty()) state.SkipWithError("7scenes-300 not found (set SLAMCAST_DATA_DIR)");
  return dir;
}

// One thread decoding 7-Scenes frames (16-bit PNG depth + JPEG colour); arg 1 = depth only.
void BM_SevenScenesRead(benchmark::State& state) {
  const std::filesystem::path dir = seven_scenes(state);
  if (dir.empty()) return;
  DatasetOptions o;
  o.load_color = state.range(0) == 0;
  const Dataset data = open_dataset(dir, o);
  read_frames(state, data.size(), [&](size_t i, Frame& frame) { data.read_into(i, frame); });
}
BENCHMARK(BM_SevenScenesRead)->Arg(0)->Arg(1)->ArgName("depth_only")->Unit(benchmark::kMillisecond)->UseRealTime();

// Loading the first 100 frames into memory on all cores (what fusion benchmarks do).
void BM_SevenScenesReadAll(benchmark::State& state) {
  const std::filesystem::path dir = seven_scenes(state);
  if (dir.empty()) return;
  DatasetOptions o;
  o.count = 100;
  const Dataset data = open_dataset(dir, o);
  for (auto _ : state) {
    auto frames = data.read_all();
    benchmark::DoNotOptimize(frames.data());
  }
  count_frames(state, 100);
}
BENCHMARK(BM_SevenScenesReadAll)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

// One thread decoding a TUM-layout folder (16-bit PNG depth + 8-bit PNG colour)
// of the synthetic room, 640x480, written to a temporary folder first.
void BM_TumRead(benchmark::State& state) {
  std::string dir = (std::filesystem::temp_directory_path() / "slamcast-bench-XXXXXX").string();
  if (!mkdtemp(dir.data())) {
    state.SkipWithError("mkdtemp failed");
    return;
  }
  SyntheticOptions o;
  o.frames = 30;
  o.render.noise = DepthNoise::kinect(1);
  write_synthetic_sequence(std::filesystem::path(dir) / "room", SyntheticSequence(o), {5000.0f, 0.0f});
  const Dataset data = open_dataset(std::filesystem::path(dir) / "room");
  read_frames(state, data.size(), [&](size_t i, Frame& frame) { data.read_into(i, frame); });
  std::filesystem::remove_all(dir);
}
BENCHMARK(BM_TumRead)->Unit(benchmark::kMillisecond)->UseRealTime();
#endif

}  // namespace

BENCHMARK_MAIN();
