#include "slamcast/bench/batch_load.h"

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/explore.grpc.pb.h"

namespace slamcast::bench {
namespace {

using Clock = std::chrono::steady_clock;

int64_t now_ns() { return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count(); }

class BatchStream : public rpc::ServerBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  BatchStream(grpc::CallbackServerContext* context, const std::string* payload)
      : ServerBidiStream(context, {64, 0}), payload_(payload) {}

 protected:
  void on_message(v1::ExploreRequest& request) override {
    v1::ExploreResponse response;
    if (request.has_hello()) {
      response.mutable_welcome()->set_session_id("bench");
    } else if (request.has_block_request()) {
      auto* batch = response.mutable_blocks();
      batch->set_request_id(request.block_request().request_id());
      batch->mutable_blocks()->set_codec(v1::BLOCK_CODEC_MC_COMPACT);
      batch->mutable_blocks()->set_payload(*payload_);
      batch->mutable_blocks()->set_block_count(request.block_request().max_blocks());
    } else {
      return;
    }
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

// Request ids are the send time, so the answer tells its own latency.
class Viewer : public rpc::ClientBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  Viewer() : ClientBidiStream({64, 0}) {}

  bool request() {
    v1::ExploreRequest request;
    request.mutable_block_request()->set_request_id(static_cast<uint64_t>(now_ns()));
    request.mutable_block_request()->set_max_blocks(512);
    return send(std::move(request)) == rpc::SendResult::kQueued;
  }

  std::vector<double> take_latencies() {
    std::lock_guard lock(mutex_);
    return std::move(latencies_);
  }
  void reset_counts() {
    take_latencies();
    answered = 0;
    payload_bytes = 0;
  }

  std::atomic<uint64_t> answered{0};
  std::atomic<uint64_t> payload_bytes{0};
  std::atomic<bool> pipelined{false};  // every answer sends the next request

 protected:
  void on_message(v1::ExploreResponse& response) override {
    if (!response.has_blocks()) return;  // the welcome
    const double latency = 1e-9 * static_cast<double>(now_ns() - static_cast<int64_t>(response.blocks().request_id()));
    {
      std::lock_guard lock(mutex_);
      latencies_.push_back(latency);
    }
    payload_bytes += response.blocks().blocks().payload().size();
    ++answered;
    if (pipelined) request();
  }

 private:
  std::mutex mutex_;
  std::vector<double> latencies_;
};

}  // namespace

struct BatchServer::Impl {
  explicit Impl(size_t payload_bytes, bool announce) : service(payload_bytes), server(options(announce)) {
    server.add_service(&service, v1::Explore::service_full_name());
    server.start();
  }
  static rpc::ServerOptions options(bool announce) {
    rpc::ServerOptions o;
    o.listen = "127.0.0.1:0";
    o.announce = announce;
    return o;
  }
  BatchService service;
  rpc::ServerRunner server;
};

BatchServer::BatchServer(size_t payload_bytes, bool announce) : impl_(std::make_unique<Impl>(payload_bytes, announce)) {}
BatchServer::~BatchServer() { impl_->server.shutdown(); }
const std::string& BatchServer::address() const { return impl_->server.address(); }
void BatchServer::run_until_signal() { impl_->server.run_until_signal(); }

std::string BatchLoad::describe() const {
  return rate_hz > 0 ? std::to_string(static_cast<int>(rate_hz)) + " Hz per viewer"
                     : "saturating, window " + std::to_string(window);
}

void add_batch_load_options(CLI::App& app, std::vector<int>& viewer_counts, BatchLoad& load, int& payload_bytes) {
  app.add_option("--viewers", viewer_counts, "Comma-separated viewer counts")->delimiter(',')->capture_default_str();
  app.add_option("--rate", load.rate_hz, "Requests per second per viewer (0: as fast as answers come)")
      ->capture_default_str();
  app.add_option("--window", load.window, "Requests in flight per viewer when --rate is 0")->capture_default_str();
  app.add_option("--payload-bytes", payload_bytes, "Batch payload size")->capture_default_str();
  app.add_option("--seconds", load.seconds, "Measured time per run")->capture_default_str();
}

struct BatchViewers::Impl {
  void close() {
    for (auto& v : viewers) v->cancel();
    for (auto& v : viewers) v->wait();
  }
  std::vector<std::unique_ptr<v1::Explore::Stub>> stubs;
  std::vector<std::shared_ptr<Viewer>> viewers;
};

BatchViewers::BatchViewers(const std::string& target, int count, const std::string& bearer_token)
    : impl_(std::make_unique<Impl>()) {
  for (int i = 0; i < count; ++i) {
    grpc::ChannelArguments args;
    args.SetInt("slamcast.viewer", i);  // a distinct argument: a connection of its own
    args.SetMaxReceiveMessageSize(64 << 20);
    impl_->stubs.push_back(
        v1::Explore::NewStub(grpc::CreateCustomChannel(target, grpc::InsecureChannelCredentials(), args)));
    auto viewer = std::make_shared<Viewer>();
    if (!bearer_token.empty()) rpc::add_bearer_token(viewer->context(), bearer_token);
    v1::ExploreRequest hello;
    hello.mutable_hello()->set_scene_id("bench");
    viewer->send(std::move(hello));
    auto* stub = impl_->stubs.back().get();
    viewer->start([stub](grpc::ClientContext* c, grpc::ClientBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* r) {
      stub->async()->Stream(c, r);
    });
    impl_->viewers.push_back(viewer);
  }
  try {
    for (auto& v : impl_->viewers) v->request();
    for (auto& v : impl_->viewers) {
      while (v->answered.load() == 0) {
        if (v->done()) throw Error(ErrorCode::kUnavailable, "viewer stream ended: " + v->wait().error_message());
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      }
      v->reset_counts();
    }
  } catch (...) {
    impl_->close();
    throw;
  }
}

BatchViewers::~BatchViewers() { impl_->close(); }

BatchLoadResult BatchViewers::run(const BatchLoad& load) {
  auto& viewers = impl_->viewers;
  for (auto& v : viewers) v->reset_counts();
  const auto start = Clock::now();
  const auto end = start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(load.seconds));
  if (load.rate_hz <= 0) {
    for (auto& v : viewers) {
      v->pipelined = true;
      for (int w = 0; w < load.window; ++w) v->request();
    }
    std::this_thread::sleep_until(end);
    for (auto& v : viewers) v->pipelined = false;
  } else {
    // One pacing thread: every period, each viewer sends a request.
    const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / load.rate_hz));
    for (auto tick = start; tick < end; tick += period) {
      std::this_thread::sleep_until(tick);
      for (auto& v : viewers) v->request();
    }
  }
  BatchLoadResult result;
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));

  std::vector<double> latencies;
  for (auto& v : viewers) {
    const std::vector<double> own = v->take_latencies();
    latencies.insert(latencies.end(), own.begin(), own.end());
    result.answered += v->answered.load();
    result.payload_bytes += v->payload_bytes.load();
  }
  result.latency = summarize_latencies(std::move(latencies));
  return result;
}

}  // namespace slamcast::bench
