// server_bench: many viewers against slamcast-model-server on loopback (issue 5, part 4).
//
// The server runs as a child process (its CPU time is read from /proc); a fully loaded model
// (7-Scenes fused by libs/fusion, or the synthetic room) is ingested first. Then, for each number of
// viewers and for compress-once on and off:
//   join    N fresh sessions pull the whole model at RATE Hz x SIZE blocks until in sync;
//   steady  the same sessions go on requesting at RATE Hz x SIZE while the source re-ingests
//           UPDATE TSDF blocks per second (a colour change of every voxel, alternating, so every
//           re-sent block with surface changes its MC block): what a live capture produces.
// Figures: request latency p50/p99 (request sent -> batch received), delivered blocks and
// bytes per second, server CPU per delivered block (in steady, the CPU the same re-ingest costs
// without viewers is subtracted), missed ticks (a viewer still waiting for 2 answers skips one).
//
//   SLAMCAST_DATA_DIR=/work/shared/data build/cpu/bin/server_bench [--viewers 1,8,32,64,128,256]
//       [--rate 100] [--blocks 512] [--update 2048] [--steady 10] [--modes once,per-request]
//       [--model 7scenes[:DIR]|synthetic|batches:FILE] [--voxel M] [--frames N] [--cache DIR]

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>

#include "slamcast/bench/block_source.h"
#include "slamcast/bench/ingest_source.h"
#include "slamcast/bench/measure.h"
#include "slamcast/bench/process.h"
#include "slamcast/bench/table.h"
#include "slamcast/core/error.h"
#include "slamcast/explore_bench/bench_client.h"
#include "slamcast/rpc/client.h"

namespace slamcast {
namespace {

using Clock = std::chrono::steady_clock;
using bench::EncodedBatch;

// Re-ingests the model at a fixed block rate on its own thread.
class Updater {
 public:
  Updater(bench::IngestSource& source, const std::vector<EncodedBatch>& a, const std::vector<EncodedBatch>& b,
          double blocks_per_second)
      : source_(source), variants_{&a, &b}, rate_(blocks_per_second) {}
  void start() {
    stop_ = false;
    thread_ = std::thread([this] { run(); });
  }
  // Stops and waits until the server applied everything sent.
  void stop() {
    stop_ = true;
    thread_.join();
    if (last_ != 0) source_.wait_ack(last_, std::chrono::seconds(120));
  }

 private:
  void run() {
    const auto begin = Clock::now();
    double sent = 0;
    while (!stop_) {
      const auto& batches = *variants_[(next_ / variants_[0]->size()) % 2];
      const EncodedBatch& batch = batches[next_ % batches.size()];
      // Wait for the time this batch is due at the given block rate.
      std::this_thread::sleep_until(begin + std::chrono::duration_cast<Clock::duration>(
                                                std::chrono::duration<double>(sent / rate_)));
      if (stop_) break;
      last_ = source_.push(batch.bytes, batch.blocks);
      sent += batch.blocks;
      ++next_;
      // Keep at most a few batches unapplied: a server that cannot keep up slows the source.
      if (last_ > 4) source_.wait_ack(last_ - 4, std::chrono::seconds(60));
    }
  }
  bench::IngestSource& source_;
  const std::vector<EncodedBatch>* variants_[2];
  double rate_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  uint64_t last_ = 0;
  size_t next_ = 0;
};

struct Row {
  std::string mode, phase;
  size_t viewers;
  explore_bench::BenchResult result;
  double server_cpu;   // seconds in the phase
  double client_cpu;
  double wall;
};

void print_row(const Row& r, double baseline_cpu_per_second) {
  const auto& x = r.result;
  const double serve_cpu = std::max(0.0, r.server_cpu - (r.phase == "steady" ? baseline_cpu_per_second * r.wall : 0.0));
  std::printf("| %s | %s | %zu | %.2f | %.1f | %.1f | %.0f | %.1f | %.3f | %.2f | %llu | %.2f |\n", r.mode.c_str(),
              r.phase.c_str(), r.viewers, r.wall, x.latency(0.5) * 1e3, x.latency(0.99) * 1e3, x.blocks_per_second(),
              x.bytes_per_second() / 1e6, x.blocks ? serve_cpu / static_cast<double>(x.blocks) * 1e6 : 0.0,
              r.server_cpu / r.wall, static_cast<unsigned long long>(x.missed_ticks), r.client_cpu / r.wall);
  std::fflush(stdout);
}

int run(int argc, char** argv) {
  CLI::App app("Many viewers against slamcast-model-server on loopback");
  std::vector<size_t> viewer_counts{1, 8, 32, 64, 128, 256};
  std::vector<std::string> modes{"once", "per-request"};
  bench::BlockSourceFlags model_source;
  double rate = 100, update = 2048, steady = 10, join_limit = 120;
  uint32_t blocks = 512;
  std::string server_binary = SLAMCAST_MODEL_SERVER_BINARY;
  app.add_option("--viewers", viewer_counts, "comma-separated numbers of viewers")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--modes", modes, "once (compress once), per-request (the paper's way), comma-separated")
      ->delimiter(',')
      ->check(CLI::IsMember({"once", "per-request"}))
      ->capture_default_str();
  app.add_option("--rate", rate, "requests per second and viewer")->capture_default_str();
  app.add_option("--blocks", blocks, "blocks per request")->capture_default_str();
  app.add_option("--update", update, "TSDF blocks per second re-ingested in the steady phase")->capture_default_str();
  app.add_option("--steady", steady, "seconds of the steady phase")->capture_default_str();
  app.add_option("--join-limit", join_limit, "seconds the join phase may take at most")->capture_default_str();
  model_source.add_to(app, "--model");
  app.add_option("--server", server_binary, "slamcast-model-server binary")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  const bench::BlockModel model = model_source.load();
  // Batches of 512 blocks; the second set has the lowest bit of every red value flipped.
  const codec::EncodeOptions level1{1};
  const auto plain = bench::encode_tsdf_batches(model, 512, codec::CodecId::kTsdfShuffleZstd, level1);
  const auto flipped =
      bench::encode_tsdf_batches(model, 512, codec::CodecId::kTsdfShuffleZstd, level1, [](TsdfBlock& block) {
        for (auto& v : block.voxels) v.r ^= 1;
      });
  std::printf("model: %s, %zu TSDF blocks, voxel %.3f m\n", model.description.c_str(), model.tsdf.size(),
              model.voxel_size);

  std::printf("\n");
  bench::print_table_header({"mode", "phase", "viewers", "s", "p50 ms", "p99 ms", "blocks/s", "MB/s", "server µs/block",
                             "server cores", "missed", "client cores"});
  for (const std::string& mode : modes) {
    // In memory: the source numbers its batches from 1, which a recovered scene takes for resends.
    bench::ListeningProcess server({server_binary, "--listen", "127.0.0.1:0", "--metrics-listen", "",
                                    "--model-data-dir", "", "--log-level", "warn", "--session-ttl", "1s",
                                    "--compress-once", mode == "once" ? "true" : "false"});
    rpc::ChannelOptions channel_options;
    channel_options.target = server.address();
    channel_options.own_connection = true;
    auto channel = rpc::make_channel(channel_options);
    auto source = std::make_shared<bench::IngestSource>();
    source->open(channel, "bench", model.voxel_size);
    const auto welcome = source->welcome(std::chrono::seconds(30));
    if (!welcome) throw Error(ErrorCode::kUnavailable, "the ingest call was not welcomed");
    if (welcome->scene_blocks() != 0 || welcome->last_durable_sequence() != 0) {
      throw Error(ErrorCode::kFailedPrecondition,
                  "the server already holds scene 'bench' (" + std::to_string(welcome->scene_blocks()) +
                      " blocks, last durable sequence " + std::to_string(welcome->last_durable_sequence()) +
                      "): its re-ingest would be taken for resends");
    }
    uint64_t last = 0;
    for (const auto& b : plain) last = source->push(b.bytes, b.blocks);
    if (!source->wait_ack(last, std::chrono::seconds(600))) throw Error(ErrorCode::kUnavailable, "model not ingested");
    Updater updater(*source, flipped, plain, update);

    // What the re-ingest alone costs the server.
    double cpu0 = server.cpu_seconds();
    auto t0 = Clock::now();
    updater.start();
    std::this_thread::sleep_for(std::chrono::duration<double>(steady));
    updater.stop();
    const double baseline = (server.cpu_seconds() - cpu0) / std::chrono::duration<double>(Clock::now() - t0).count();
    std::printf("| %s | re-ingest only | 0 | %.2f | | | | | | %.2f | | |\n", mode.c_str(), steady, baseline);

    for (size_t n : viewer_counts) {
      // The previous round's sessions expire (TTL 1 s, housekeeping every second).
      std::this_thread::sleep_for(std::chrono::milliseconds(2500));
      explore_bench::BenchOptions options;
      options.channel = channel_options;
      options.scene = "bench";
      options.viewers = n;
      options.rate_hz = rate;
      options.max_blocks = blocks;
      explore_bench::BenchViewers viewers(options);

      options.until_synced = true;
      options.duration = std::chrono::milliseconds(static_cast<int64_t>(join_limit * 1e3));
      cpu0 = server.cpu_seconds();
      double own0 = bench::process_cpu_seconds();
      t0 = Clock::now();
      Row join{mode, "join", viewers.connected(), viewers.run(options), 0, 0, 0};
      join.wall = std::chrono::duration<double>(Clock::now() - t0).count();
      join.server_cpu = server.cpu_seconds() - cpu0;
      join.client_cpu = bench::process_cpu_seconds() - own0;
      print_row(join, baseline);

      options.until_synced = false;
      options.duration = std::chrono::milliseconds(static_cast<int64_t>(steady * 1e3));
      updater.start();
      std::this_thread::sleep_for(std::chrono::milliseconds(500));  // updates flowing
      cpu0 = server.cpu_seconds();
      own0 = bench::process_cpu_seconds();
      t0 = Clock::now();
      Row row{mode, "steady", viewers.connected(), viewers.run(options), 0, 0, 0};
      row.wall = std::chrono::duration<double>(Clock::now() - t0).count();
      row.server_cpu = server.cpu_seconds() - cpu0;
      row.client_cpu = bench::process_cpu_seconds() - own0;
      updater.stop();
      print_row(row, baseline);
    }
    source->writes_done();
    source->wait_for(std::chrono::seconds(10));
  }
  return 0;
}

}  // namespace
}  // namespace slamcast

int main(int argc, char** argv) {
  try {
    return slamcast::run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "server_bench: %s\n", e.what());
    return 1;
  }
}
