// The cost of libs/rpc's bounded callback streams in the model server's pattern: viewers send
// BlockRequests on an Explore stream at a fixed rate and get one McBlockBatch back per request,
// whose payload is a cached byte string (compress-once), all on loopback in one process.
//
//   rpc_stream_bench [--viewers 1,8,32,64] [--rate 100] [--payload-bytes 131072] [--seconds 3]
//
// Prints one row per viewer count: requests answered per second, p50/p99/max latency from
// sending a request to receiving its batch, payload MB/s, and process CPU time (client and
// server together) per request. --rate 0 instead runs each viewer as fast as it can with
// --window requests in flight (throughput).

#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include "slamcast/rpc/cli.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/explore.grpc.pb.h"

namespace {

namespace rpc = slamcast::rpc;
namespace v1 = slamcast::v1;
using Clock = std::chrono::steady_clock;

int64_t now_ns() { return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count(); }

double cpu_seconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
}

// Answers each BlockRequest with a batch carrying the shared payload.
class BatchStream : public rpc::ServerBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  BatchStream(grpc::CallbackServerContext* context, const std::string* payload)
      : ServerBidiStream(context, {64, 0}), payload_(payload) {}

 protected:
  void on_message(v1::ExploreRequest& request) override {
    v1::ExploreResponse response;
    auto* batch = response.mutable_blocks();
    batch->set_request_id(request.block_request().request_id());
    batch->mutable_blocks()->set_codec(v1::BLOCK_CODEC_MC_COMPACT);
    batch->mutable_blocks()->set_payload(*payload_);
    batch->mutable_blocks()->set_block_count(request.block_request().max_blocks());
    if (send(std::move(response)) != rpc::SendResult::kQueued) {
      finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "viewer does not read"));
    }
  }

 private:
  const std::string* payload_;
};

class BatchService final : public v1::Explore::CallbackService {
 public:
  explicit BatchService(size_t payload_bytes) : payload_(payload_bytes, '\x5a') {}
  grpc::ServerBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* Stream(grpc::CallbackServerContext* c) override {
    return rpc::start_stream<BatchStream>(c, &payload_).get();
  }

 private:
  const std::string payload_;
};

class Viewer : public rpc::ClientBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  Viewer() : ClientBidiStream({64, 0}) {}

  bool request() {
    v1::ExploreRequest request;
    request.mutable_block_request()->set_request_id(static_cast<uint64_t>(now_ns()));
    request.mutable_block_request()->set_max_blocks(512);
    return send(std::move(request)) == rpc::SendResult::kQueued;
  }

  std::vector<int64_t> take_latencies() {
    std::lock_guard lock(mutex_);
    return std::move(latencies_ns_);
  }
  std::atomic<uint64_t> answered{0};
  std::atomic<uint64_t> payload_bytes{0};
  std::atomic<bool> pipelined{false};

 protected:
  void on_message(v1::ExploreResponse& response) override {
    const int64_t latency = now_ns() - static_cast<int64_t>(response.blocks().request_id());
    {
      std::lock_guard lock(mutex_);
      latencies_ns_.push_back(latency);
    }
    payload_bytes += response.blocks().blocks().payload().size();
    ++answered;
    if (pipelined) request();
  }

 private:
  std::mutex mutex_;
  std::vector<int64_t> latencies_ns_;
};

struct Row {
  int viewers;
  double requests_per_second, p50_ms, p99_ms, max_ms, mb_per_second, cpu_us_per_request;
};

Row run(const std::string& address, int viewers, double rate, int window, double seconds) {
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  std::vector<std::unique_ptr<v1::Explore::Stub>> stubs;
  std::vector<std::shared_ptr<Viewer>> clients;
  for (int i = 0; i < viewers; ++i) {
    grpc::ChannelArguments args;
    args.SetInt("slamcast.viewer", i);  // one connection per viewer, as with real clients
    args.SetMaxReceiveMessageSize(64 << 20);
    channels.push_back(grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args));
    stubs.push_back(v1::Explore::NewStub(channels.back()));
    auto viewer = std::make_shared<Viewer>();
    auto* stub = stubs.back().get();
    viewer->start([stub](grpc::ClientContext* c, grpc::ClientBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* r) {
      stub->async()->Stream(c, r);
    });
    clients.push_back(viewer);
  }
  // Warm-up: one round trip each.
  for (auto& v : clients) v->request();
  for (auto& v : clients) {
    while (v->answered.load() == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    v->take_latencies();
  }
  for (auto& v : clients) v->answered = 0, v->payload_bytes = 0;

  const double cpu_start = cpu_seconds();
  const auto start = Clock::now();
  const auto end = start + std::chrono::duration<double>(seconds);
  if (rate <= 0) {
    for (auto& v : clients) {
      v->pipelined = true;
      for (int w = 0; w < window; ++w) v->request();
    }
    std::this_thread::sleep_until(end);
    for (auto& v : clients) v->pipelined = false;
  } else {
    // One pacing thread: every period, each viewer sends a request.
    const auto period = std::chrono::duration<double>(1.0 / rate);
    for (auto tick = start; tick < end; tick += std::chrono::duration_cast<Clock::duration>(period)) {
      std::this_thread::sleep_until(tick);
      for (auto& v : clients) v->request();
    }
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // let answers in flight arrive
  const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
  const double cpu = cpu_seconds() - cpu_start;

  std::vector<int64_t> latencies;
  uint64_t answered = 0, bytes = 0;
  for (auto& v : clients) {
    auto l = v->take_latencies();
    latencies.insert(latencies.end(), l.begin(), l.end());
    answered += v->answered.load();
    bytes += v->payload_bytes.load();
    v->cancel();
  }
  for (auto& v : clients) v->wait();
  std::sort(latencies.begin(), latencies.end());
  const auto pct = [&](double p) {
    if (latencies.empty()) return 0.0;
    return 1e-6 * static_cast<double>(latencies[std::min(latencies.size() - 1, static_cast<size_t>(p * latencies.size()))]);
  };
  return Row{viewers,
             static_cast<double>(answered) / elapsed,
             pct(0.50),
             pct(0.99),
             latencies.empty() ? 0 : 1e-6 * static_cast<double>(latencies.back()),
             static_cast<double>(bytes) / elapsed / 1e6,
             answered == 0 ? 0 : 1e6 * cpu / static_cast<double>(answered)};
}

std::vector<int> parse_list(const std::string& text) {
  std::vector<int> out;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) out.push_back(std::stoi(item));
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  rpc::CommandLine cli("rpc_stream_bench", "Request/batch round trips over libs/rpc streams on loopback.");
  std::string viewer_list = "1,8,32,64";
  double rate = 100, seconds = 3;
  int payload_bytes = 128 * 1024, window = 4;
  std::string log_level = "warn";
  cli.app().add_option("--viewers", viewer_list, "Comma-separated viewer counts")->capture_default_str();
  cli.app().add_option("--rate", rate, "Requests per second per viewer (0: as fast as possible)")->capture_default_str();
  cli.app().add_option("--window", window, "Requests in flight per viewer when --rate is 0")->capture_default_str();
  cli.app().add_option("--payload-bytes", payload_bytes, "Batch payload size")->capture_default_str();
  cli.app().add_option("--seconds", seconds, "Measured time per row")->capture_default_str();
  cli.add_log_level_flag(log_level);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

  return rpc::run_main([&] {
    BatchService service(static_cast<size_t>(payload_bytes));
    rpc::ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.announce = false;
    rpc::ServerRunner server(options);
    server.add_service(&service, v1::Explore::service_full_name());
    server.start();
    std::printf("payload %d bytes, %s, %.0f s per row, %u hardware threads\n", payload_bytes,
                rate > 0 ? (std::to_string(static_cast<int>(rate)) + " Hz per viewer").c_str()
                         : ("saturating, window " + std::to_string(window)).c_str(),
                seconds, std::thread::hardware_concurrency());
    std::printf("| viewers | requests/s | p50 ms | p99 ms | max ms | payload MB/s | CPU us/request |\n");
    std::printf("|---|---|---|---|---|---|---|\n");
    for (int viewers : parse_list(viewer_list)) {
      const Row r = run("127.0.0.1:" + std::to_string(server.port()), viewers, rate, window, seconds);
      std::printf("| %d | %.0f | %.2f | %.2f | %.2f | %.1f | %.1f |\n", r.viewers, r.requests_per_second, r.p50_ms,
                  r.p99_ms, r.max_ms, r.mb_per_second, r.cpu_us_per_request);
      std::fflush(stdout);
    }
    server.shutdown();
    return 0;
  });
}
