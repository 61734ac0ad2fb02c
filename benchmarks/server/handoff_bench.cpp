// handoff_bench: a 7-Scenes-sized scene handed from one model server to another (ingest.proto,
// step 7) over loopback gRPC, both servers in this process with data directories.
//
// Per run: A holds the scene (ingested as a finished capture), the ring file is replaced so
// that B owns it, and A hands it off. Figures: seconds from the ring change to A's copy being
// deleted (and from the handoff's first message at B), blocks/s, bytes on the wire per block
// (against the raw 6 KiB and the capture's own uplink bytes of the same model), the process's
// CPU (both servers, per block handed), and what a viewer polling B (a hello every 10 ms)
// saw: how long it was told to retry ("arriving", "held by another model server") before its
// welcome, and whether it ever got NOT_FOUND.
//
//   SLAMCAST_DATA_DIR=/work/shared/data build/cpu/bin/handoff_bench [--source 7scenes|synthetic|batches:FILE]
//       [--rates 0,20000000] [--batch-blocks 512] [--runs 2] [--memory]

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include "slamcast/bench/block_source.h"
#include "slamcast/bench/ingest_source.h"
#include "slamcast/bench/measure.h"
#include "slamcast/bench/table.h"
#include "slamcast/core/error.h"
#include "slamcast/model_server/server.h"
#include "slamcast/v1/explore.grpc.pb.h"

namespace slamcast {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
constexpr const char* kScene = "handoff-bench";

double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// The sum of a counter's series that carry every label of `labels` ("name=value").
double counter(model_server::ModelServer& server, const std::string& name, const std::vector<std::string>& labels = {}) {
  double sum = 0;
  for (const auto& family : server.metrics().registry()->Collect()) {
    if (family.name != name) continue;
    for (const auto& metric : family.metric) {
      size_t found = 0;
      for (const auto& pair : metric.label) found += std::count(labels.begin(), labels.end(), pair.name + "=" + pair.value);
      if (found == labels.size()) sum += metric.counter.value;
    }
  }
  return sum;
}

// A model server of the ring with its data directory (none with --memory).
struct Replica {
  Replica(const std::string& ring, bool memory, uint64_t rate, uint32_t batch_blocks) {
    model_server::ServerConfig config;
    config.flags.server.listen = "127.0.0.1:0";
    config.flags.server.announce = false;
    config.flags.metrics_listen = "";
    config.snapshot_interval = std::chrono::milliseconds(0);
    if (!memory) {
      dir = fs::temp_directory_path() / ("slamcast-handoff-bench-" + std::to_string(::getpid()) + "-" +
                                         std::to_string(reinterpret_cast<uintptr_t>(this)));
      fs::remove_all(dir);
      config.data_dir = dir.string();
    }
    config.peers = "file:" + ring;
    config.resolve_interval = std::chrono::milliseconds(20);
    config.handoff_interval = std::chrono::milliseconds(200);
    config.handoff_max_bytes_per_second = rate;
    config.handoff_batch_blocks = batch_blocks;
    server = std::make_unique<model_server::ModelServer>(config);
    server->start();
    address = "127.0.0.1:" + std::to_string(server->port());
  }
  ~Replica() {
    server.reset();
    if (!dir.empty()) fs::remove_all(dir);
  }
  std::unique_ptr<model_server::ModelServer> server;
  std::string address;
  fs::path dir;
};

void write_ring(const std::string& file, const std::string& address) {
  {
    std::ofstream out(file + ".new");
    out << address << "\n";
  }
  fs::rename(file + ".new", file);
}

// Hellos to B every 10 ms until one is welcomed: when the first retry answer and the welcome came.
class ViewerProbe {
 public:
  explicit ViewerProbe(const std::string& target)
      : stub_(v1::Explore::NewStub(grpc::CreateChannel(target, grpc::InsecureChannelCredentials()))) {}
  void start(Clock::time_point origin) {
    origin_ = origin;
    thread_ = std::thread([this] { run(); });
  }
  void join() { thread_.join(); }
  double welcomed_after = -1;  // seconds after the origin
  int retry_answers = 0;
  int not_found = 0;
  std::string last_retry;

 private:
  void run() {
    const auto deadline = origin_ + std::chrono::minutes(10);
    while (Clock::now() < deadline) {
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
      auto stream = stub_->Stream(&context);
      v1::ExploreRequest hello;
      hello.mutable_hello()->set_scene_id(kScene);
      hello.mutable_hello()->set_client_name("handoff-bench probe");
      stream->Write(hello);
      v1::ExploreResponse response;
      if (stream->Read(&response) && response.has_welcome()) {
        welcomed_after = seconds(Clock::now() - origin_);
        context.TryCancel();
        stream->Finish();
        return;
      }
      const grpc::Status status = stream->Finish();
      if (status.error_code() == grpc::StatusCode::NOT_FOUND) {
        ++not_found;
      } else {
        ++retry_answers;
        last_retry = status.error_message();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  std::unique_ptr<v1::Explore::Stub> stub_;
  Clock::time_point origin_;
  std::thread thread_;
};

struct Result {
  double total = 0;       // ring change -> A's copy deleted, B's arrival complete
  double streaming = 0;   // B's scene created by the handoff -> complete
  double sent_bytes = 0;  // handoff messages, A's counter
  double cpu = 0;         // process CPU seconds over `total`
  double uplink = 0;      // the capture's Ingest bytes into A for the same model
  double ingest = 0;      // seconds that ingest took (pre-encoded 1024-block batches)
  std::unique_ptr<ViewerProbe> probe;
};

Result hand_off(const bench::BlockModel& model, const fs::path& ring, bool memory, uint64_t rate,
                uint32_t batch_blocks) {
  Replica a(ring.string(), memory, rate, batch_blocks);
  Replica b(ring.string(), memory, rate, batch_blocks);
  write_ring(ring.string(), a.address);
  Result result;
  const auto ingest_start = Clock::now();
  bench::ingest_block_model(a.address, kScene, model);
  result.ingest = seconds(Clock::now() - ingest_start);
  result.uplink = counter(*a.server, "slamcast_model_server_bytes_total", {"rpc=ingest", "direction=in"});
  // A has read the ring (it owns the scene) before B is given it.
  std::this_thread::sleep_for(std::chrono::milliseconds(200));

  result.probe = std::make_unique<ViewerProbe>(b.address);
  ViewerProbe* probe = result.probe.get();
  const double cpu0 = bench::process_cpu_seconds();
  const auto t0 = Clock::now();
  std::fprintf(stderr, "handing %zu blocks from %s to %s\n", model.tsdf.size(), a.address.c_str(), b.address.c_str());
  write_ring(ring.string(), b.address);
  probe->start(t0);
  std::optional<Clock::time_point> arrived;
  while (true) {
    const auto scene = b.server->scenes().find(kScene);
    if (scene && !arrived) arrived = Clock::now();
    if (scene && !scene->arriving() && scene->tsdf_block_count() == model.tsdf.size() &&
        !a.server->scenes().find(kScene)) {
      break;
    }
    if (Clock::now() - t0 > std::chrono::minutes(10)) throw Error(ErrorCode::kUnavailable, "the handoff did not end within 10 minutes");
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  const auto done = Clock::now();
  result.total = seconds(done - t0);
  result.streaming = seconds(done - *arrived);
  result.cpu = bench::process_cpu_seconds() - cpu0;
  result.sent_bytes = counter(*a.server, "slamcast_model_server_handoff_sent_bytes_total");
  probe->join();
  return result;
}

int run(int argc, char** argv) {
  CLI::App app("A 7-Scenes-sized scene handed between two in-process model servers over loopback gRPC");
  bench::BlockSourceFlags source;
  std::vector<uint64_t> rates{0, 20000000};
  uint32_t batch_blocks = 512;
  int runs = 2;
  bool memory = false;
  source.add_to(app);
  app.add_option("--rates", rates, "--handoff-max-bytes-per-second values (0: no limit), comma-separated")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--batch-blocks", batch_blocks, "--handoff-batch-blocks")->capture_default_str();
  app.add_option("--runs", runs, "runs per rate")->capture_default_str();
  app.add_flag("--memory", memory, "servers without data directories");
  CLI11_PARSE(app, argc, argv);
  spdlog::set_level(spdlog::level::err);

  const bench::BlockModel model = source.load();
  const double blocks = static_cast<double>(model.tsdf.size());
  // What the sender's encoding alone costs (one thread, as the sender encodes).
  const double encode_start = bench::thread_cpu_seconds();
  const auto encoded = bench::encode_tsdf_batches(model, batch_blocks, codec::CodecId::kTsdfShuffleZstd, {});
  const double encode = bench::thread_cpu_seconds() - encode_start;
  std::printf("model: %s, %zu TSDF blocks, voxel %.3f m; %s; %u blocks per message\n\n", model.description.c_str(),
              model.tsdf.size(), model.voxel_size, memory ? "in memory" : "data directories (fsync)", batch_blocks);
  bench::print_table_header({"limit B/s", "run", "ring change -> done s", "streaming s", "blocks/s", "wire B/block",
                             "vs raw 6 KiB", "vs capture uplink", "MB/s", "process cores", "CPU µs/block",
                             "viewer told to retry s", "retry answers", "NOT_FOUND"},
                            "rrrrrrrrrrrrrr");
  double uplink = 0, ingest = 0;
  for (const uint64_t rate : rates) {
    for (int i = 0; i < runs; ++i) {
      const fs::path ring = fs::temp_directory_path() / ("slamcast-handoff-bench-ring-" + std::to_string(::getpid()));
      const Result r = hand_off(model, ring, memory, rate, batch_blocks);
      fs::remove(ring);  // once the servers that read it are gone
      const ViewerProbe* probe = r.probe.get();
      uplink = r.uplink;
      ingest = r.ingest;
      const double per_block = r.sent_bytes / blocks;
      std::printf("| %s | %d | %.2f | %.2f | %.0f | %.0f | %.1f %% | %.2f | %.1f | %.2f | %.1f | %.2f | %d | %d |\n",
                  rate == 0 ? "none" : std::to_string(rate).c_str(), i + 1, r.total, r.streaming, blocks / r.streaming,
                  per_block, 100.0 * per_block / sizeof(TsdfBlock), r.sent_bytes / r.uplink,
                  r.sent_bytes / r.streaming / 1e6, r.cpu / r.total, r.cpu / blocks * 1e6, probe->welcomed_after,
                  probe->retry_answers, probe->not_found);
      std::fflush(stdout);
      if (i == 0 && rate == rates.front()) std::fprintf(stderr, "viewer was told: %s\n", probe->last_retry.c_str());
    }
  }
  std::printf("\ncapture uplink of the same model (1024-block tsdf-shuffle-zstd batches, one pass): %.0f B/block; "
              "its ingest into A (encoding included) took %.2f s\n",
              uplink / blocks, ingest);
  std::printf("encoding the model alone (tsdf-shuffle-zstd, %u-block batches, one thread): %.2f s CPU, %.0f blocks/s\n",
              batch_blocks, encode, blocks / encode);
  return 0;
}

}  // namespace
}  // namespace slamcast

int main(int argc, char** argv) {
  try {
    return slamcast::run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "handoff_bench: %s\n", e.what());
    return 1;
  }
}
