// server_bench: many viewers against slamcast-model-server on loopback (issue 5, part 4).
//
// The server runs as a child process (its CPU time is read from /proc); a fully loaded model
// (7-Scenes stand-in fusion, or the synthetic room) is ingested first. Then, for each number of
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
//       [--model 7scenes|synthetic|batches:FILE]

#include <signal.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>

#include "block_source.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/explore_bench/bench_client.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/ingest.grpc.pb.h"

extern char** environ;

namespace slamcast {
namespace {

using Clock = std::chrono::steady_clock;

// ---- The server as a child process ----

class ServerProcess {
 public:
  explicit ServerProcess(const std::vector<std::string>& argv) {
    int fds[2];
    if (pipe(fds) != 0) throw std::runtime_error("pipe failed");
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    if (posix_spawn(&pid_, args[0], &actions, nullptr, args.data(), environ) != 0) {
      throw std::runtime_error("cannot start " + argv[0]);
    }
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    out_ = fdopen(fds[0], "r");
    char line[512];
    while (fgets(line, sizeof line, out_) != nullptr) {
      const std::string text(line);
      if (text.rfind("listening on ", 0) == 0) {
        port_ = std::stoi(text.substr(text.rfind(':') + 1));
        return;
      }
    }
    throw std::runtime_error("the server did not start");
  }
  ~ServerProcess() {
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    if (out_) fclose(out_);
  }
  int port() const { return port_; }
  // User + system CPU seconds of the whole process so far.
  double cpu_seconds() const {
    std::ifstream in("/proc/" + std::to_string(pid_) + "/stat");
    std::string all((std::istreambuf_iterator<char>(in)), {});
    std::istringstream fields(all.substr(all.rfind(')') + 2));
    std::string skip;
    for (int i = 3; i < 14; ++i) fields >> skip;  // fields 3..13
    double utime = 0, stime = 0;
    fields >> utime >> stime;
    return (utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
  }

 private:
  pid_t pid_ = -1;
  FILE* out_ = nullptr;
  int port_ = 0;
};

double own_cpu_seconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_utime.tv_sec + usage.ru_stime.tv_sec + 1e-6 * (usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
}

// ---- The capture side: ingests pre-encoded batches, waits for acknowledgements ----

class Source final : public rpc::ClientBidiStream<v1::IngestRequest, v1::IngestResponse> {
 public:
  Source() : ClientBidiStream(rpc::QueueLimits{4096, 0}) {}
  void open(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene, float voxel) {
    v1::IngestRequest hello;
    hello.mutable_hello()->set_scene_id(scene);
    hello.mutable_hello()->set_source_id("bench-capture");
    hello.mutable_hello()->set_voxel_size(voxel);
    hello.mutable_hello()->set_truncation_distance(4 * voxel);
    send(std::move(hello));
    stub_ = v1::Ingest::NewStub(channel);
    start([this](grpc::ClientContext* c, grpc::ClientBidiReactor<v1::IngestRequest, v1::IngestResponse>* r) {
      stub_->async()->Stream(c, r);
    });
  }
  uint64_t push(const std::string& batch, uint32_t blocks) {
    v1::IngestRequest request;
    request.mutable_blocks()->set_sequence(++sequence_);
    auto* b = request.mutable_blocks()->mutable_batch();
    b->set_codec(v1::BLOCK_CODEC_TSDF_SHUFFLE_ZSTD);
    b->set_payload(batch);
    b->set_block_count(blocks);
    if (send(std::move(request)) != rpc::SendResult::kQueued) throw std::runtime_error("ingest queue full");
    return sequence_;
  }
  // The welcome; nullopt when the call ended first or the time ran out.
  std::optional<v1::IngestWelcome> welcome(std::chrono::seconds timeout) {
    std::unique_lock lock(mutex_);
    cv_.wait_for(lock, timeout, [&] { return welcome_.has_value() || ended_; });
    return welcome_;
  }
  bool wait_ack(uint64_t sequence, std::chrono::seconds timeout) {
    std::unique_lock lock(mutex_);
    return cv_.wait_for(lock, timeout, [&] { return acked_ >= sequence || ended_; }) && acked_ >= sequence;
  }

 protected:
  void on_message(v1::IngestResponse& response) override {
    {
      std::lock_guard lock(mutex_);
      if (response.has_welcome()) {
        welcome_ = response.welcome();
      } else if (response.has_ack()) {
        acked_ = std::max(acked_, response.ack().durable_sequence());
      } else {
        return;
      }
    }
    cv_.notify_all();
  }
  void on_done(const grpc::Status& status) override {
    if (!status.ok()) std::fprintf(stderr, "ingest ended: %s\n", status.error_message().c_str());
    {
      std::lock_guard lock(mutex_);
      ended_ = true;
    }
    cv_.notify_all();
  }

 private:
  std::unique_ptr<v1::Ingest::Stub> stub_;
  uint64_t sequence_ = 0;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::optional<v1::IngestWelcome> welcome_;
  uint64_t acked_ = 0;
  bool ended_ = false;
};

struct Batch {
  std::string bytes;
  uint32_t blocks;
};

// The model as batches of 512 blocks; variant 1 has the lowest bit of every red value flipped.
std::vector<Batch> encode(const bench::BlockModel& model, int variant) {
  std::vector<BlockKey> keys;
  for (const auto& [k, b] : model.tsdf) keys.push_back(k);
  std::sort(keys.begin(), keys.end());
  std::vector<Batch> out;
  for (size_t begin = 0; begin < keys.size(); begin += 512) {
    const size_t n = std::min<size_t>(512, keys.size() - begin);
    std::vector<BlockKey> ks(keys.begin() + begin, keys.begin() + begin + n);
    std::vector<TsdfBlock> bs;
    for (BlockKey k : ks) {
      TsdfBlock b = model.tsdf.at(k);
      if (variant == 1) {
        for (auto& v : b.voxels) v.r ^= 1;
      }
      bs.push_back(b);
    }
    const auto bytes = codec::encode_tsdf_batch(codec::CodecId::kTsdfShuffleZstd, ks, bs, codec::EncodeOptions{1});
    out.push_back({std::string(bytes.begin(), bytes.end()), static_cast<uint32_t>(n)});
  }
  return out;
}

// Re-ingests the model at a fixed block rate on its own thread.
class Updater {
 public:
  Updater(Source& source, const std::vector<Batch>& a, const std::vector<Batch>& b, double blocks_per_second)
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
      const Batch& batch = batches[next_ % batches.size()];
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
  Source& source_;
  const std::vector<Batch>* variants_[2];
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
  std::string viewers_list = "1,8,32,64,128,256";
  std::string modes = "once,per-request";
  std::string model_spec;
  double rate = 100, update = 2048, steady = 10, join_limit = 120;
  uint32_t blocks = 512;
  std::string server_binary = SLAMCAST_MODEL_SERVER_BINARY;
  app.add_option("--viewers", viewers_list, "comma-separated numbers of viewers");
  app.add_option("--modes", modes, "once (compress once), per-request (the paper's way), comma-separated");
  app.add_option("--rate", rate, "requests per second and viewer");
  app.add_option("--blocks", blocks, "blocks per request");
  app.add_option("--update", update, "TSDF blocks per second re-ingested in the steady phase");
  app.add_option("--steady", steady, "seconds of the steady phase");
  app.add_option("--join-limit", join_limit, "seconds the join phase may take at most");
  app.add_option("--model", model_spec, "7scenes, synthetic or batches:FILE (default: 7scenes when present)");
  app.add_option("--server", server_binary, "slamcast-model-server binary");
  CLI11_PARSE(app, argc, argv);

  bench::SourceOptions source_options;
  source_options.cache_dir = std::filesystem::path(SLAMCAST_BINARY_DIR) / "bench-cache";
  if (model_spec.empty()) model_spec = bench::default_seven_scenes_dir().empty() ? "synthetic" : "7scenes";
  const bench::BlockModel model = bench::load_block_model(model_spec, source_options);
  const auto plain = encode(model, 0);
  const auto flipped = encode(model, 1);
  std::printf("model: %s, %zu TSDF blocks, voxel %.3f m\n", model.description.c_str(), model.tsdf.size(),
              model.voxel_size);

  std::vector<size_t> counts;
  for (std::stringstream list(viewers_list); list.good();) {
    std::string item;
    std::getline(list, item, ',');
    if (!item.empty()) counts.push_back(std::stoul(item));
  }
  std::printf("\n| mode | phase | viewers | s | p50 ms | p99 ms | blocks/s | MB/s | server µs/block | server cores | missed | client cores |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (std::stringstream list(modes); list.good();) {
    std::string mode;
    std::getline(list, mode, ',');
    if (mode.empty()) continue;
    // In memory: the source numbers its batches from 1, which a recovered scene takes for resends.
    ServerProcess server({server_binary, "--listen", "127.0.0.1:0", "--metrics-listen", "", "--model-data-dir", "",
                          "--log-level", "warn", "--session-ttl", "1s", "--compress-once",
                          mode == "once" ? "true" : "false"});
    rpc::ChannelOptions channel_options;
    channel_options.target = "127.0.0.1:" + std::to_string(server.port());
    channel_options.own_connection = true;
    auto channel = rpc::make_channel(channel_options);
    auto source = std::make_shared<Source>();
    source->open(channel, "bench", model.voxel_size);
    const auto welcome = source->welcome(std::chrono::seconds(30));
    if (!welcome) throw std::runtime_error("the ingest call was not welcomed");
    if (welcome->scene_blocks() != 0 || welcome->last_durable_sequence() != 0) {
      throw std::runtime_error("the server already holds scene 'bench' (" + std::to_string(welcome->scene_blocks()) +
                               " blocks, last durable sequence " + std::to_string(welcome->last_durable_sequence()) +
                               "): its re-ingest would be taken for resends");
    }
    uint64_t last = 0;
    for (const auto& b : plain) last = source->push(b.bytes, b.blocks);
    if (!source->wait_ack(last, std::chrono::seconds(600))) throw std::runtime_error("model not ingested");
    Updater updater(*source, flipped, plain, update);

    // What the re-ingest alone costs the server.
    double cpu0 = server.cpu_seconds();
    auto t0 = Clock::now();
    updater.start();
    std::this_thread::sleep_for(std::chrono::duration<double>(steady));
    updater.stop();
    const double baseline = (server.cpu_seconds() - cpu0) / std::chrono::duration<double>(Clock::now() - t0).count();
    std::printf("| %s | re-ingest only | 0 | %.2f | | | | | | %.2f | | |\n", mode.c_str(), steady, baseline);

    for (size_t n : counts) {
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
      double own0 = own_cpu_seconds();
      t0 = Clock::now();
      Row join{mode, "join", viewers.connected(), viewers.run(options), 0, 0, 0};
      join.wall = std::chrono::duration<double>(Clock::now() - t0).count();
      join.server_cpu = server.cpu_seconds() - cpu0;
      join.client_cpu = own_cpu_seconds() - own0;
      print_row(join, baseline);

      options.until_synced = false;
      options.duration = std::chrono::milliseconds(static_cast<int64_t>(steady * 1e3));
      updater.start();
      std::this_thread::sleep_for(std::chrono::milliseconds(500));  // updates flowing
      cpu0 = server.cpu_seconds();
      own0 = own_cpu_seconds();
      t0 = Clock::now();
      Row row{mode, "steady", viewers.connected(), viewers.run(options), 0, 0, 0};
      row.wall = std::chrono::duration<double>(Clock::now() - t0).count();
      row.server_cpu = server.cpu_seconds() - cpu0;
      row.client_cpu = own_cpu_seconds() - own0;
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
