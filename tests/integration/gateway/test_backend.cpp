#include "test_backend.h"

#include <algorithm>
#include <optional>

#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/happens_before.h"
#include "slamcast/rpc/routing.h"

namespace slamcast::test {
namespace {

using rpc::SendResult;

void record_call(BackendStats& stats, grpc::CallbackServerContext* context) {
  const auto& metadata = context->client_metadata();
  const auto it = metadata.find("authorization");
  std::lock_guard lock(stats.mutex);
  stats.tokens.emplace_back(it == metadata.end() ? "" : std::string(it->second.data(), it->second.size()));
  stats.peers.push_back(context->peer());
}

}  // namespace

std::string block_bytes(const std::string& scene, uint64_t index) {
  std::string bytes(64, '\0');
  for (int i = 0; i < 8; ++i) bytes[i] = static_cast<char>(index >> (8 * i));
  uint64_t state = rpc::stable_hash(scene + "#" + std::to_string(index));
  for (size_t i = 8; i < bytes.size(); ++i) {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    bytes[i] = static_cast<char>(state >> 56);
  }
  return bytes;
}

class ExploreStream : public rpc::ServerBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  ExploreStream(grpc::CallbackServerContext* context, TestBackend* backend)
      : ServerBidiStream(context, {16, 0}), backend_(backend) {
    ++backend_->stats.explore_streams;
    record_call(backend_->stats, context);
  }

 protected:
  void on_message(v1::ExploreRequest& request) override {
    if (!session_) {
      hello(request);
      return;
    }
    ++backend_->stats.messages;
    if (!request.has_block_request()) return;  // poses and the rest: counted only
    const auto& block_request = request.block_request();
    v1::ExploreResponse response;
    auto* batch = response.mutable_blocks();
    batch->set_request_id(block_request.request_id());
    {
      std::lock_guard lock(session_->mutex);
      const uint64_t n = std::min<uint64_t>(block_request.max_blocks(), backend_->model_blocks - session_->next);
      std::string payload;
      for (uint64_t i = 0; i < n; ++i) payload += block_bytes(session_->scene, session_->next + i);
      session_->next += n;
      batch->mutable_blocks()->set_codec(v1::BLOCK_CODEC_MC_ZSTD);
      batch->mutable_blocks()->set_block_count(static_cast<uint32_t>(n));
      batch->mutable_blocks()->set_payload(std::move(payload));
      batch->set_pending_blocks(backend_->model_blocks - session_->next);
      batch->set_model_blocks(backend_->model_blocks);
      batch->set_complete(session_->next == backend_->model_blocks);
    }
    if (send(std::move(response)) != SendResult::kQueued) {
      throw Error(ErrorCode::kResourceExhausted, "test backend: pipelined too deep");
    }
  }

  void on_writable() override { flood(); }
  void on_cancel() override { ++backend_->stats.cancelled; }
  void on_done() override { ++backend_->stats.done; }

 private:
  void hello(const v1::ExploreRequest& request) {
    if (!request.has_hello()) throw Error(ErrorCode::kInvalidArgument, "test backend: hello first");
    const auto& hello = request.hello();
    {
      std::lock_guard lock(backend_->stats.mutex);
      backend_->stats.scenes.push_back(hello.scene_id());
    }
    if (hello.scene_id() == "missing") throw Error(ErrorCode::kNotFound, "unknown scene 'missing'");
    if (hello.client_name() == "fail") throw Error(ErrorCode::kFailedPrecondition, "scripted failure");
    std::string id = hello.session_id();
    bool resumed = false;
    session_ = backend_->session(hello.scene_id(), id, resumed);
    if (resumed) ++backend_->stats.resumed;
    v1::ExploreResponse response;
    auto* welcome = response.mutable_welcome();
    welcome->set_session_id(id);
    welcome->set_resumed(resumed);
    welcome->set_codec(v1::BLOCK_CODEC_MC_ZSTD);
    welcome->set_model_blocks(backend_->model_blocks);
    {
      std::lock_guard lock(session_->mutex);
      welcome->set_pending_blocks(backend_->model_blocks - session_->next);
    }
    welcome->mutable_limits()->set_max_blocks_per_request(4096);
    send(std::move(response));
    const std::string flood_prefix = "flood:";
    if (hello.client_name().rfind(flood_prefix, 0) == 0) {
      std::lock_guard lock(flood_mutex_);
      flood_bytes_ = std::stoul(hello.client_name().substr(flood_prefix.size()));
    }
    flood();
  }

  // Pushes batches until the queue is full; on_writable() goes on.
  void flood() {
    std::lock_guard lock(flood_mutex_);
    if (flood_bytes_ == 0) return;
    while (true) {
      v1::ExploreResponse response;
      response.mutable_blocks()->set_request_id(flood_sequence_ + 1);
      response.mutable_blocks()->mutable_blocks()->set_payload(std::string(flood_bytes_, 'f'));
      const SendResult result = send(std::move(response));
      if (result != SendResult::kQueued) return;
      ++flood_sequence_;
      backend_->stats.flood_bytes += flood_bytes_;
    }
  }

  TestBackend* backend_;
  std::shared_ptr<TestBackend::Session> session_;
  std::mutex flood_mutex_;
  size_t flood_bytes_ = 0;
  uint64_t flood_sequence_ = 0;
};

class CaptureStream : public rpc::ServerBidiStream<v1::CaptureRequest, v1::CaptureResponse> {
 public:
  CaptureStream(grpc::CallbackServerContext* context, TestBackend* backend)
      : ServerBidiStream(context, {16, 0}), backend_(backend) {
    ++backend_->stats.capture_streams;
    record_call(backend_->stats, context);
  }

 protected:
  void on_message(v1::CaptureRequest& request) override {
    if (!accepted_) {
      if (!request.has_hello()) throw Error(ErrorCode::kInvalidArgument, "test backend: hello first");
      {
        std::lock_guard lock(backend_->stats.mutex);
        backend_->stats.capture_scenes.push_back(request.hello().scene_id());
      }
      if (request.hello().scene_id() == "busy") throw Error(ErrorCode::kAlreadyExists, "scene 'busy' is captured");
      accepted_ = true;
      v1::CaptureResponse response;
      response.mutable_accepted()->set_session_id("capture-" + std::to_string(backend_->port()));
      response.mutable_accepted()->set_backend("cpu");
      response.mutable_accepted()->set_max_frames_in_flight(4);
      send(std::move(response));
      if (request.hello().device_name() == "stall") pause_reads();
      return;
    }
    ++backend_->stats.messages;
    v1::CaptureResponse response;
    if (request.has_frame()) {
      ++frames_;
      auto* ack = response.mutable_ack();
      ack->set_sequence(request.frame().sequence());
      ack->set_result(v1::FRAME_RESULT_FUSED);
      ack->set_frames_received(frames_);
      ack->set_frames_fused(frames_);
    } else if (request.has_end()) {
      response.mutable_complete()->set_frames_received(frames_);
      response.mutable_complete()->set_frames_fused(frames_);
    } else {
      return;
    }
    if (send(std::move(response)) != SendResult::kQueued) {
      throw Error(ErrorCode::kResourceExhausted, "test backend: too many frames in flight");
    }
  }
  void on_cancel() override { ++backend_->stats.cancelled; }
  void on_done() override { ++backend_->stats.done; }

 private:
  TestBackend* backend_;
  bool accepted_ = false;
  uint64_t frames_ = 0;
};

class TestBackend::ExploreService : public v1::Explore::CallbackService {
 public:
  explicit ExploreService(TestBackend* backend) : backend_(backend) {}
  grpc::ServerBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* Stream(grpc::CallbackServerContext* c) override {
    auto stream = rpc::start_stream<ExploreStream>(c, backend_);
    streams.add(stream);
    return stream.get();
  }
  rpc::StreamRegistry<ExploreStream> streams;

 private:
  TestBackend* backend_;
};

class TestBackend::CaptureService : public v1::Capture::CallbackService {
 public:
  explicit CaptureService(TestBackend* backend) : backend_(backend) {}
  grpc::ServerBidiReactor<v1::CaptureRequest, v1::CaptureResponse>* Stream(grpc::CallbackServerContext* c) override {
    auto stream = rpc::start_stream<CaptureStream>(c, backend_);
    streams.add(stream);
    return stream.get();
  }
  rpc::StreamRegistry<CaptureStream> streams;

 private:
  TestBackend* backend_;
};

class TestBackend::AdminService : public v1::Admin::CallbackService {
 public:
  explicit AdminService(TestBackend* backend) : backend_(backend) {}

  grpc::ServerUnaryReactor* ListScenes(grpc::CallbackServerContext* context, const v1::ListScenesRequest*,
                                       v1::ListScenesResponse* response) override {
    const rpc::HandlerScope handler;
    record_call(backend_->stats, context);
    ++backend_->stats.list_calls;
    for (const std::string& scene : backend_->scenes()) response->add_scenes()->set_scene_id(scene);
    auto* reactor = context->DefaultReactor();
    reactor->Finish(grpc::Status::OK);
    return reactor;
  }

  grpc::ServerUnaryReactor* GetScene(grpc::CallbackServerContext* context, const v1::GetSceneRequest* request,
                                     v1::SceneInfo* response) override {
    const rpc::HandlerScope handler;
    record_call(backend_->stats, context);
    auto* reactor = context->DefaultReactor();
    if (!known(request->scene_id())) {
      reactor->Finish(grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown scene '" + request->scene_id() + "'"));
      return reactor;
    }
    response->set_scene_id(request->scene_id());
    response->set_tsdf_blocks(backend_->model_blocks);
    reactor->Finish(grpc::Status::OK);
    return reactor;
  }

  grpc::ServerWriteReactor<v1::BlockBatch>* ExportScene(grpc::CallbackServerContext* context,
                                                        const v1::ExportSceneRequest* request) override {
    const rpc::HandlerScope handler;
    record_call(backend_->stats, context);
    // Writes the batches one after the other; annotated for ThreadSanitizer like every reactor
    // of ours (rpc/happens_before.h).
    class Export : public grpc::ServerWriteReactor<v1::BlockBatch> {
     public:
      Export(std::string scene, uint64_t blocks, uint32_t per_batch, bool known)
          : scene_(std::move(scene)), blocks_(blocks), per_batch_(per_batch == 0 ? 100 : per_batch) {
        if (!known) {
          finish(grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown scene '" + scene_ + "'"));
          return;
        }
        next();
      }
      void OnWriteDone(bool ok) override {
        SLAMCAST_HAPPENS_AFTER(this);
        if (!ok) return finish(grpc::Status(grpc::StatusCode::CANCELLED, "write failed"));
        next();
      }
      void OnDone() override {
        SLAMCAST_HAPPENS_AFTER(this);
        delete this;
      }

     private:
      void next() {
        if (sent_ == blocks_) return finish(grpc::Status::OK);
        const uint64_t n = std::min<uint64_t>(per_batch_, blocks_ - sent_);
        batch_.Clear();
        std::string payload;
        for (uint64_t i = 0; i < n; ++i) payload += block_bytes(scene_, sent_ + i);
        batch_.set_payload(std::move(payload));
        batch_.set_block_count(static_cast<uint32_t>(n));
        sent_ += n;
        SLAMCAST_HAPPENS_BEFORE(this);
        const rpc::GrpcCode grpc;
        StartWrite(&batch_);
      }
      void finish(const grpc::Status& status) {
        SLAMCAST_HAPPENS_BEFORE(this);
        const rpc::GrpcCode grpc;
        Finish(status);
      }
      std::string scene_;
      uint64_t blocks_;
      uint32_t per_batch_;
      uint64_t sent_ = 0;
      v1::BlockBatch batch_;
    };
    return new Export(request->scene_id(), backend_->model_blocks, request->max_blocks_per_batch(),
                      known(request->scene_id()));
  }

 private:
  bool known(const std::string& scene) {
    const auto scenes = backend_->scenes();
    return std::find(scenes.begin(), scenes.end(), scene) != scenes.end();
  }
  TestBackend* backend_;
};

TestBackend::TestBackend(uint64_t blocks, int port, const TestBackendTls& tls)
    : model_blocks(blocks),
      explore_(std::make_unique<ExploreService>(this)),
      capture_(std::make_unique<CaptureService>(this)),
      admin_(std::make_unique<AdminService>(this)) {
  rpc::ServerOptions options;
  options.listen = "127.0.0.1:" + std::to_string(port);
  options.announce = false;
  options.drain_timeout = std::chrono::seconds(2);
  options.tls_cert_file = tls.cert_file;
  options.tls_key_file = tls.key_file;
  options.tls_client_ca_file = tls.client_ca_file;
  options.tls_client_allow = tls.client_allow;
  server_ = std::make_unique<rpc::ServerRunner>(options);
  server_->add_service(explore_.get(), v1::Explore::service_full_name());
  server_->add_service(capture_.get(), v1::Capture::service_full_name());
  server_->add_service(admin_.get(), v1::Admin::service_full_name());
  server_->add_drain_hook([this] {
    const grpc::Status status(grpc::StatusCode::UNAVAILABLE, "test backend shutting down");
    explore_->streams.finish_all(status);
    capture_->streams.finish_all(status);
  });
  server_->start();
  address_ = server_->address();
}

TestBackend::~TestBackend() { stop(); }

void TestBackend::stop() { server_->shutdown(); }

std::shared_ptr<TestBackend::Session> TestBackend::session(const std::string& scene, std::string& id, bool& resumed) {
  std::lock_guard lock(sessions_mutex_);
  if (!id.empty()) {
    const auto it = sessions_.find(id);
    if (it != sessions_.end() && it->second->scene == scene) {
      resumed = true;
      return it->second;
    }
  }
  resumed = false;
  id = "session-" + std::to_string(port()) + "-" + std::to_string(++next_session_);
  auto session = std::make_shared<Session>();
  session->scene = scene;
  sessions_[id] = session;
  return session;
}

std::vector<std::string> TestBackend::scenes() {
  std::lock_guard lock(sessions_mutex_);
  std::set<std::string> scenes;
  for (const auto& [id, session] : sessions_) scenes.insert(session->scene);
  return {scenes.begin(), scenes.end()};
}

}  // namespace slamcast::test
