// End-to-end benchmark of the reconstruction service: capture clients -> slamcast-reconstruction
// -> model server, all in one process on loopback (real gRPC, real sockets).
//
//   reconstruction_bench [--sessions N] [--rate HZ] [--frames N] [--voxel M] [--device cpu|cuda|auto]
//                        [--source 7scenes|synthetic] [--package-blocks N] [--codec C] [--data-dir DIR]
//                        [--frame-queue N] [--pool-blocks N]
//
// Frames are encoded once up front (7-Scenes: the dataset's PNG depth and JPEG colour files as
// they are; synthetic: zstd16 depth + JPEG), so the service's decoding is part of what is
// measured and the clients' cost is not. Per run it prints frames/s per session and in total,
// drops, frame latency (arrival -> integrated), package latency (arrival of the newest frame
// in a package -> the model server's durable ack), the time from EndOfCapture to
// CaptureComplete, RC -> model-server bytes per TSDF block beside the paper's TSDF 512, and the
// mean and p99 of each service stage (from its Prometheus histograms: wait, decode, fuse, ...).
// Without arguments: one session as fast as the service accepts on the CPU, or, with a CUDA
// device, 30 and 40 sessions at 30 Hz.

#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <numeric>
#include <thread>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "slamcast/capture/player.h"
#include "slamcast/core/device.h"
#include "slamcast/model_server/server.h"
#include "slamcast/reconstruction/server.h"
#include "slamcast/rpc/client.h"

namespace {

using namespace slamcast;

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5));
  return v[i];
}

double cpu_seconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
         static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec) * 1e-6;
}

struct Options {
  std::vector<int> sessions{1};
  double rate = 0;
  size_t frames = 300;
  float voxel = 0.01f;
  std::string device = "auto";
  std::string cuda_wait = "auto";
  std::string source = "auto";
  uint32_t package_blocks = 512;
  std::string codec = "tsdf-shuffle-zstd";
  std::string data_dir;
  uint32_t pool_blocks = 1u << 16;
  uint32_t frame_queue = 1;
};

struct Run {
  int sessions = 0;
  double wall = 0;
  double cpu = 0;
  uint64_t frames_sent = 0, fused = 0, dropped = 0;
  std::vector<double> fps;
  std::vector<double> frame_latency, ack_latency, end_latency;
  uint64_t blocks_sent = 0, payload_bytes = 0, model_blocks = 0, packages = 0;
  std::string backend;
  std::string stages;  // mean / p99 ms per frame (per package for encode) of each stage
  bool ok = true;
};

// The q-quantile of a Prometheus histogram, interpolated linearly inside its bucket (the
// estimate histogram_quantile() gives); accurate to the bucket width (a factor of 2 here).
double histogram_quantile(const prometheus::ClientMetric::Histogram& h, double q) {
  const double rank = q * static_cast<double>(h.sample_count);
  double lower = 0;
  uint64_t below = 0;
  for (const auto& bucket : h.bucket) {
    if (static_cast<double>(bucket.cumulative_count) >= rank) {
      if (std::isinf(bucket.upper_bound)) return lower;
      const uint64_t in_bucket = bucket.cumulative_count - below;
      const double fraction = in_bucket ? (rank - static_cast<double>(below)) / static_cast<double>(in_bucket) : 1.0;
      return lower + (bucket.upper_bound - lower) * fraction;
    }
    lower = bucket.upper_bound;
    below = bucket.cumulative_count;
  }
  return lower;
}

// "stage mean/p99" in ms per frame (per package for encode), of every stage that ran.
std::string stage_times(const std::shared_ptr<prometheus::Registry>& registry) {
  std::string out;
  for (const auto& family : registry->Collect()) {
    if (family.name != "slamcast_reconstruction_stage_seconds") continue;
    for (const auto& metric : family.metric) {
      if (metric.histogram.sample_count == 0) continue;
      std::string stage;
      for (const auto& label : metric.label) {
        if (label.name == "stage") stage = label.value;
      }
      char text[96];
      std::snprintf(text, sizeof text, "%s %.2f/%.1f  ", stage.c_str(),
                    metric.histogram.sample_sum * 1e3 / static_cast<double>(metric.histogram.sample_count),
                    histogram_quantile(metric.histogram, 0.99) * 1e3);
      out += text;
    }
  }
  return out;
}

Run run_once(const Options& o, int sessions, const v1::CaptureHello& hello, const std::vector<v1::RgbdFrame>& frames) {
  model_server::ServerConfig ms;
  ms.flags.server.listen = "127.0.0.1:0";
  ms.flags.server.announce = false;
  ms.flags.metrics_listen = "";
  ms.data_dir = o.data_dir.empty() ? "" : o.data_dir + "/run-" + std::to_string(sessions);
  model_server::ModelServer model_server(ms);
  model_server.start();

  std::mutex mutex;
  std::vector<reconstruction::SessionReport> reports;
  reconstruction::ReconstructionConfig rc;
  rc.flags.server.listen = "127.0.0.1:0";
  rc.flags.server.announce = false;
  rc.flags.metrics_listen = "";
  rc.model_server = "127.0.0.1:" + std::to_string(model_server.port());
  rc.device = o.device;
  rc.cuda_wait = o.cuda_wait;
  rc.voxel_size = o.voxel;
  rc.package_blocks = o.package_blocks;
  rc.codec = codec::codec_from_name(o.codec);
  rc.max_sessions = static_cast<uint32_t>(std::max(64, sessions));
  rc.pool_blocks = o.pool_blocks;
  rc.frame_queue = o.frame_queue;
  rc.on_session_done = [&](const reconstruction::SessionReport& r) {
    std::lock_guard lock(mutex);
    reports.push_back(r);
  };
  reconstruction::ReconstructionServer server(rc);
  server.start();

  Run run;
  run.sessions = sessions;
  std::vector<capture::PlayResult> results(sessions);
  std::vector<std::thread> players;
  const double cpu0 = cpu_seconds();
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < sessions; ++i) {
    players.emplace_back([&, i] {
      rpc::ChannelOptions channel;
      channel.target = "127.0.0.1:" + std::to_string(server.port());
      channel.own_connection = true;
      capture::PlayOptions play;
      play.scene_id = "bench-" + std::to_string(i);
      play.rate = o.rate;
      play.voxel_size = o.voxel;
      results[i] = capture::play_frames(hello, frames, rpc::make_channel(channel), play);
    });
  }
  for (auto& t : players) t.join();
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (server.active_sessions() != 0 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  run.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  run.stages = stage_times(server.metrics().registry());
  run.cpu = cpu_seconds() - cpu0;
  for (const auto& r : results) {
    if (!r.status.ok() || !r.complete) {
      std::fprintf(stderr, "session failed: %s\n", r.status.error_message().c_str());
      run.ok = false;
      continue;
    }
    run.frames_sent += r.progress.sent;
    run.fused += r.complete->frames_fused();
    run.dropped += r.complete->frames_dropped();
    run.fps.push_back(static_cast<double>(r.complete->frames_fused()) / r.seconds_to_end);
    run.end_latency.push_back(r.seconds_to_complete - r.seconds_to_end);
    run.backend = r.accepted.backend();
  }
  std::lock_guard lock(mutex);
  for (const auto& r : reports) {
    run.frame_latency.insert(run.frame_latency.end(), r.frame_latencies.begin(), r.frame_latencies.end());
    run.ack_latency.insert(run.ack_latency.end(), r.ack_latencies.begin(), r.ack_latencies.end());
    run.blocks_sent += r.blocks_sent;
    run.payload_bytes += r.payload_bytes_sent;
    run.model_blocks += r.model_blocks;
    run.packages += r.packages_sent;
  }
  return run;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  CLI::App app("End-to-end benchmark: capture clients -> reconstruction -> model server on loopback");
  std::string sessions_text;
  app.add_option("--sessions", sessions_text, "Concurrent capture sessions, a comma-separated list of runs");
  app.add_option("--rate", o.rate, "Frames per second per session; 0: as fast as the service accepts");
  app.add_option("--frames", o.frames, "Frames per session");
  app.add_option("--voxel", o.voxel, "Voxel size, metres");
  app.add_option("--device", o.device, "auto, cpu or cuda");
  app.add_option("--cuda-wait", o.cuda_wait, "auto, spin, yield or block (--cuda-wait of the service)")
      ->check(CLI::IsMember({"auto", "spin", "yield", "block"}));
  app.add_option("--source", o.source, "7scenes, synthetic or auto (7-Scenes when the data folder exists)");
  app.add_option("--package-blocks", o.package_blocks, "Blocks per package");
  app.add_option("--codec", o.codec, "tsdf-shuffle-zstd or tsdf-zstd");
  app.add_option("--data-dir", o.data_dir, "Model-server data directory (fsync'd durability); empty: in memory");
  app.add_option("--pool-blocks", o.pool_blocks, "Active pool of each session, blocks");
  app.add_option("--frame-queue", o.frame_queue, "Frames the service queues while fusing (--frame-queue)");
  CLI11_PARSE(app, argc, argv);
  spdlog::set_level(spdlog::level::warn);

  const bool gpu = o.device != "cpu" && cuda_available();
  if (!sessions_text.empty()) {
    o.sessions.clear();
    for (size_t start = 0; start <= sessions_text.size();) {
      const size_t comma = std::min(sessions_text.find(',', start), sessions_text.size());
      o.sessions.push_back(std::stoi(sessions_text.substr(start, comma - start)));
      start = comma + 1;
    }
  } else if (gpu && argc == 1) {
    o.sessions = {30, 40};
    o.rate = 30;
  }
  const char* env = std::getenv("SLAMCAST_DATA_DIR");
  const std::filesystem::path data = std::filesystem::path(env && *env ? env : SLAMCAST_SOURCE_DIR "/../shared/data") /
                                     "7scenes-300";
  const bool seven = o.source == "7scenes" || (o.source == "auto" && std::filesystem::exists(data));

  std::unique_ptr<capture::FrameFeed> feed;
  if (seven) {
    dataset::DatasetOptions slice;
    slice.count = o.frames;
    feed = capture::open_dataset_feed(data, slice);
  } else {
    dataset::SyntheticOptions synthetic;
    synthetic.frames = o.frames;
    synthetic.render.min_depth = 0.2f;
    synthetic.render.max_depth = 5.0f;
    feed = capture::synthetic_feed(synthetic);
  }
  std::vector<v1::RgbdFrame> frames(feed->size());
  for (size_t i = 0; i < frames.size(); ++i) frames[i] = feed->frame(i, true);
  size_t frame_bytes = 0;
  for (const auto& f : frames) frame_bytes += f.ByteSizeLong();
  std::printf("source %s, %zu frames (%.0f KB each on the wire), voxel %.0f mm, %s, package %u blocks, %u hw threads\n",
              seven ? "7scenes-300" : "synthetic room", frames.size(),
              static_cast<double>(frame_bytes) / static_cast<double>(frames.size()) / 1e3, o.voxel * 1e3,
              o.codec.c_str(), o.package_blocks, std::thread::hardware_concurrency());
  std::printf("%8s %-7s %7s %9s %9s %8s %8s %8s %8s %8s %8s %8s %9s %8s %9s %7s %9s\n", "sessions", "backend", "rate",
              "fps/sess", "fps total", "dropped", "fuse p50", "fuse p99", "ack p50", "ack p99", "end max", "blocks",
              "B/block", "raw %", "B/model", "Mbit/s", "cpu ms/fr");
  bool ok = true;
  for (int sessions : o.sessions) {
    const Run run = run_once(o, sessions, feed->hello(), frames);
    ok = ok && run.ok;
    const double fps_min = run.fps.empty() ? 0 : *std::min_element(run.fps.begin(), run.fps.end());
    const double fps_total = std::accumulate(run.fps.begin(), run.fps.end(), 0.0);
    const double per_block = run.blocks_sent ? static_cast<double>(run.payload_bytes) / run.blocks_sent : 0;
    const double per_model = run.model_blocks ? static_cast<double>(run.payload_bytes) / run.model_blocks : 0;
    const double capture_seconds = run.fps.empty() ? 0 : static_cast<double>(frames.size()) / fps_min;
    std::printf("%8d %-7s %7.0f %9.1f %9.1f %8llu %7.1fms %7.1fms %7.0fms %7.0fms %7.2fs %8llu %9.0f %7.1f%% %9.0f %7.1f %9.2f\n",
                sessions, run.backend.c_str(), o.rate, fps_min, fps_total, static_cast<unsigned long long>(run.dropped),
                percentile(run.frame_latency, 0.5) * 1e3, percentile(run.frame_latency, 0.99) * 1e3,
                percentile(run.ack_latency, 0.5) * 1e3, percentile(run.ack_latency, 0.99) * 1e3,
                run.end_latency.empty() ? 0 : *std::max_element(run.end_latency.begin(), run.end_latency.end()),
                static_cast<unsigned long long>(run.blocks_sent), per_block, 100.0 * per_block / 6144.0, per_model,
                capture_seconds > 0 ? static_cast<double>(run.payload_bytes) * 8 / 1e6 / capture_seconds / sessions : 0,
                run.fused ? run.cpu * 1e3 / static_cast<double>(run.fused) : 0);
    std::printf("         stages, mean/p99 ms: %s\n", run.stages.c_str());
    std::fflush(stdout);
  }
  return ok ? 0 : 1;
}
