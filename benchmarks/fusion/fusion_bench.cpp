// Milliseconds per frame of the fusion pipeline, per stage and in total.
//
//   fusion_bench [--source 7scenes|synthetic|FILE] [--frames N] [--voxel 0.005,0.01]
//                [--mode given|track] [--backend cpu|cuda] [--repeat R] [--threads T]
//                [--pool BLOCKS] [--sessions S]
//
// --mode given integrates with the dataset's poses (allocation + integration +
// swap-out: the comparison with Open3D); --mode track tracks every frame after
// the first by ICP (raycast + ICP + allocation + integration + swap-out).
// Frames are decoded before timing. fusion_gpu_bench is this program with the
// CUDA backend and, by default, the packed frames beside the bundle
// (<bin>/../data/7scenes-100.scfp), else the synthetic room (640x480, Kinect
// noise). --sessions S runs S pipelines at once, one host thread each, on the
// same frames (one GPU: how many capture sessions it serves at 30 Hz).

#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>

#include "bench_frames.h"
#include "slamcast/core/timer.h"
#include "slamcast/core/device.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/dataset/trajectory.h"
#include "slamcast/fusion/pipeline.h"

#ifndef FUSION_BENCH_CUDA
#define FUSION_BENCH_CUDA 0
#endif

namespace {

using namespace slamcast;
using namespace slamcast::fusion;

struct Args {
  std::string source = "7scenes";
  size_t frames = 100;
  std::vector<float> voxels{0.01f, 0.005f};
  bool track = false;
  Backend backend = FUSION_BENCH_CUDA ? Backend::kCuda : Backend::kCpu;
  int repeat = 3;
  size_t threads = 0;
  uint32_t pool_blocks = FusionOptions{}.pool_blocks;
  uint32_t host_reserve_blocks = FusionOptions{}.host_reserve_blocks;
  size_t sessions = 1;
  CudaWait cuda_wait = CudaWait::kAuto;
};

// Exits (through CLI11) on --help and on bad or unknown options.
Args parse(int argc, char** argv) {
  Args a;
#if FUSION_BENCH_CUDA
  const std::filesystem::path packed =
      std::filesystem::canonical("/proc/self/exe").parent_path() / ".." / "data" / "7scenes-100.scfp";
  a.source = std::filesystem::exists(packed) ? packed.string() : "synthetic";
#endif
  CLI::App app("Milliseconds per frame of the fusion pipeline, per stage and in total");
  std::string mode = "given", backend(to_string(a.backend)), cuda_wait(to_string(a.cuda_wait));
  app.add_option("--source", a.source, "7scenes, synthetic or a packed frame file")->capture_default_str();
  app.add_option("--frames", a.frames)->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--voxel", a.voxels, "voxel sizes in metres")
      ->delimiter(',')
      ->capture_default_str()
      ->check(CLI::Range(0.001, 1.0));
  app.add_option("--mode", mode, "given: the dataset's poses; track: ICP")
      ->capture_default_str()
      ->check(CLI::IsMember({"given", "track"}));
  app.add_option("--backend", backend)->capture_default_str()->check(CLI::IsMember({"cpu", "cuda"}));
  app.add_option("--repeat", a.repeat, "runs; the best counts")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--threads", a.threads, "0: all cores")->capture_default_str();
  app.add_option("--pool", a.pool_blocks, "GPU pool blocks")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--host-reserve", a.host_reserve_blocks,
                 "blocks of host swap storage kept paged in ahead of swap-out (0: fault in on the frame path)")
      ->capture_default_str();
  app.add_option("--sessions", a.sessions, "pipelines at once")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--cuda-wait", cuda_wait, "how host threads wait for the GPU")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "spin", "yield", "block"}));
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    std::exit(app.exit(e));
  }
  a.track = mode == "track";
  a.backend = parse_backend(backend);
  a.cuda_wait = parse_cuda_wait(cuda_wait);
  return a;
}

// CPU time of the whole process (all threads): robust where other jobs share the cores.
double process_cpu_ms() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

struct Totals {
  StageTimings sum;
  double cpu_ms = 0;
  std::vector<double> alloc_integrate;
  size_t frames = 0, lost = 0;
  double visible = 0, fresh = 0, swapped_in = 0, swapped_out = 0;
  uint64_t waits = 0;  // host waits for the device (CUDA)
  uint32_t most_waits = 0;
  void add(const FrameResult& r) {
    const StageTimings& t = r.timings;
    sum.upload_ms += t.upload_ms;
    sum.raycast_ms += t.raycast_ms;
    sum.icp_ms += t.icp_ms;
    sum.allocation_ms += t.allocation_ms;
    sum.integration_ms += t.integration_ms;
    sum.swap_out_ms += t.swap_out_ms;
    sum.total_ms += t.total_ms;
    alloc_integrate.push_back(t.allocation_ms + t.integration_ms);
    visible += r.visible_blocks;
    fresh += r.new_blocks;
    swapped_in += r.swapped_in;
    swapped_out += r.swapped_out;
    waits += r.host_waits;
    most_waits = std::max(most_waits, r.host_waits);
    ++frames;
    lost += r.tracking == TrackingState::kLost;
  }
};

FusionOptions pipeline_options(const Args& args, float voxel, ThreadPool& pool) {
  FusionOptions o;
  o.voxel_size = voxel;
  o.backend = args.backend;
  o.thread_pool = &pool;
  o.pool_blocks = args.pool_blocks;
  o.host_reserve_blocks = args.host_reserve_blocks;
  return o;
}

// S sessions at once on the same frames: aggregate frames per second over the
// wall time, and how many 30 Hz sessions that is.
void run_sessions(const Args& args, const std::vector<dataset::Frame>& frames, ThreadPool& pool) {
  std::printf("%zu sessions at once, %s\n", args.sessions, args.track ? "tracking" : "given poses");
  std::printf("%-6s %10s %12s %12s %12s %6s\n", "voxel", "wall s", "frames/s", "ms/frame", "30 Hz sess", "lost");
  for (float voxel : args.voxels) {
    std::vector<std::unique_ptr<FusionPipeline>> pipelines;
    for (size_t s = 0; s < args.sessions; ++s) {
      pipelines.push_back(std::make_unique<FusionPipeline>(pipeline_options(args, voxel, pool)));
    }
    std::vector<size_t> lost(args.sessions, 0);
    const Stopwatch wall;
    std::vector<std::thread> threads;
    for (size_t s = 0; s < args.sessions; ++s) {
      threads.emplace_back([&, s] {
        for (size_t i = 0; i < frames.size(); ++i) {
          const bool given = !args.track || i == 0;
          const FrameResult r = pipelines[s]->process(frames[i], given ? frames[i].ground_truth : std::nullopt);
          lost[s] += r.tracking == TrackingState::kLost;
        }
      });
    }
    for (std::thread& t : threads) t.join();
    const double seconds = wall.elapsed_seconds();
    size_t total_lost = 0;
    for (size_t l : lost) total_lost += l;
    const double fps = static_cast<double>(frames.size() * args.sessions) / seconds;
    std::printf("%-6.3f %10.2f %12.1f %12.3f %12.1f %6zu\n", voxel, seconds, fps, 1000.0 / fps, fps / 30.0,
                total_lost);
  }
}

}  // namespace

int main(int argc, char** argv) {
  const Args args = parse(argc, argv);
  if (args.backend == Backend::kCuda) set_cuda_wait(args.cuda_wait);
  ThreadPool pool(args.threads);
  std::printf("fusion_bench: source %s, %zu frames, backend %s, mode %s, %zu threads%s%s%s%s\n", args.source.c_str(),
              args.frames, std::string(to_string(args.backend)).c_str(), args.track ? "track" : "given",
              pool.concurrency(), args.backend == Backend::kCuda ? ", device " : "",
              args.backend == Backend::kCuda ? cuda_device_name(0).c_str() : "",
              args.backend == Backend::kCuda ? ", CUDA wait " : "",
              args.backend == Backend::kCuda ? std::string(to_string(cuda_wait())).c_str() : "");
  const std::vector<dataset::Frame> frames = bench::load_frames(args.source, args.frames);
  const Intrinsics k = frames.at(0).intrinsics;
  std::printf("%zu frames of %dx%d\n\n", frames.size(), k.width, k.height);
  if (args.sessions > 1) {
    run_sessions(args, frames, pool);
    return 0;
  }
  std::printf("%-6s %8s %8s %8s %8s %8s %8s %8s %8s | %9s %9s %8s %8s %6s %6s %6s\n", "voxel", "upload", "raycast",
              "icp", "alloc", "integr", "swap", "total", "a+i med", "a+i fps", "total fps", "cpu ms", "blocks", "lost",
              "waits", "max w");
  std::string report;
  for (float voxel : args.voxels) {
    Totals best;
    double best_total = 1e300;
    size_t blocks = 0;
    uint64_t host_chunks_on_demand = 0;
    double ate = 0;
    for (int r = 0; r < args.repeat; ++r) {
      FusionPipeline pipeline(pipeline_options(args, voxel, pool));
      Totals t;
      std::vector<Pose> estimate, reference;
      for (size_t i = 0; i < frames.size(); ++i) {
        const bool given = !args.track || i == 0;
        const double cpu0 = process_cpu_ms();
        const FrameResult res = pipeline.process(frames[i], given ? frames[i].ground_truth : std::nullopt);
        t.cpu_ms += process_cpu_ms() - cpu0;
        t.add(res);
        estimate.push_back(res.pose);
        reference.push_back(*frames[i].ground_truth);
      }
      if (t.sum.total_ms < best_total) {
        best_total = t.sum.total_ms;
        best = t;
        blocks = pipeline.block_count();
        host_chunks_on_demand = pipeline.stats().host_chunks_on_demand;
        ate = dataset::absolute_trajectory_error(estimate, reference, dataset::TrajectoryAlignment::kNone).rmse;
      }
    }
    const double n = static_cast<double>(best.frames);
    std::vector<double> ai = best.alloc_integrate;
    std::sort(ai.begin(), ai.end());
    const double ai_mean = (best.sum.allocation_ms + best.sum.integration_ms) / n;
    char line[512];
    std::snprintf(line, sizeof(line),
                  "%-6.3f %8.3f %8.3f %8.3f %8.3f %8.3f %8.3f %8.3f %8.3f | %9.1f %9.1f %8.2f %8zu %6zu %6.2f %6u",
                  voxel, best.sum.upload_ms / n, best.sum.raycast_ms / n, best.sum.icp_ms / n,
                  best.sum.allocation_ms / n, best.sum.integration_ms / n, best.sum.swap_out_ms / n,
                  best.sum.total_ms / n, ai[ai.size() / 2], 1000.0 / ai_mean, 1000.0 * n / best.sum.total_ms,
                  best.cpu_ms / n, blocks, best.lost, static_cast<double>(best.waits) / n, best.most_waits);
    std::printf("%s\n", line);
    std::printf("       blocks per frame: %.0f visible, %.0f new, %.0f swapped in, %.0f swapped out; host swap "
                "chunks faulted in on the frame path: %llu\n",
                best.visible / n, best.fresh / n, best.swapped_in / n, best.swapped_out / n,
                static_cast<unsigned long long>(host_chunks_on_demand));
    if (args.track) std::printf("       ATE against the dataset poses: %.4f m\n", ate);
    report += line;
    report += "\n";
  }
  std::printf("\n(ms per frame, mean over frames, best of %d runs; a+i = allocation + integration; cpu ms = CPU "
              "time of all threads per frame; waits = host waits for the device per frame, mean and most; on CUDA "
              "raycast is device time and icp the rest of tracking)\n",
              args.repeat);
  if (const char* dir = std::getenv("SLAMCAST_LOG_DIR"); dir && *dir) {
    std::ofstream(std::filesystem::path(dir) / (std::string(FUSION_BENCH_CUDA ? "fusion_gpu_bench" : "fusion_bench") +
                                                (args.track ? "-track" : "-given") + ".txt"))
        << report;
  }
  return 0;
}
