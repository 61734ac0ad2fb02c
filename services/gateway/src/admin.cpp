#include "admin.h"

#include <algorithm>
#include <optional>
#include <vector>

#include <grpcpp/generic/generic_stub.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/happens_before.h"
#include "slamcast/v1/admin.grpc.pb.h"

namespace slamcast::gateway {
namespace {

constexpr char kListScenes[] = "/slamcast.v1.Admin/ListScenes";
constexpr char kGetScene[] = "/slamcast.v1.Admin/GetScene";
constexpr char kExportScene[] = "/slamcast.v1.Admin/ExportScene";

std::string bytes_of(const grpc::ByteBuffer& buffer) {
  std::vector<grpc::Slice> slices;
  std::string bytes;
  if (buffer.Dump(&slices).ok()) {
    for (const grpc::Slice& slice : slices) bytes.append(reinterpret_cast<const char*>(slice.begin()), slice.size());
  }
  return bytes;
}

grpc::ByteBuffer buffer_of(const std::string& bytes) {
  grpc::Slice slice(bytes);
  return grpc::ByteBuffer(&slice, 1);
}

// Any method no service claims.
class Unimplemented : public rpc::ServerBidiStream<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  explicit Unimplemented(grpc::CallbackServerContext* context) : ServerBidiStream(context) {}

 protected:
  void on_message(grpc::ByteBuffer&) override {}
};

// ListScenes: one request, then the merged answers of every model-server replica.
class ListScenesStream : public rpc::ServerBidiStream<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  ListScenesStream(grpc::CallbackServerContext* context, const RelayedService* relayed, const RelaySettings* settings)
      : ServerBidiStream(context), relayed_(relayed), settings_(settings), token_(rpc::bearer_token(*context)) {
    relayed_->active_streams->Increment();
    // Any valid admin token; its scene filters the answer.
    const rpc::TokenCheck check = rpc::verify_token(*settings_->secret, token_);
    if (!check.ok()) {
      token_error_ = check.error;
    } else {
      token_error_ = rpc::authorize(*check.claims, std::nullopt, {rpc::Role::kAdmin});
      scene_filter_ = check.claims->scene;
    }
  }

  // Right after start_stream(): ends the call when the token does not allow it.
  void check_token() {
    if (!token_error_) return;
    settings_->auth_failures[static_cast<int>(*token_error_)]->Increment();
    finish(rpc::to_status(*token_error_));
  }

 protected:
  void on_message(grpc::ByteBuffer& message) override { request_ = bytes_of(message); }

  void on_reads_done() override {
    if (token_error_) {
      finish(rpc::to_status(*token_error_));  // check_token() may not have run yet
      return;
    }
    std::vector<std::string> replicas;
    try {
      replicas = relayed_->backends->replicas();
    } catch (const Error&) {
      relayed_->backend_errors->Increment();
      throw;
    }
    auto self = std::static_pointer_cast<ListScenesStream>(shared_from_this());
    {
      std::lock_guard lock(mutex_);
      outstanding_ = replicas.size();
    }
    for (const std::string& replica : replicas) {
      auto call = std::make_shared<Call>(self, settings_->backend_calls, relayed_->backends->channel(replica));
      call->request = buffer_of(request_);
      if (!token_.empty()) call->context->AddMetadata("authorization", "Bearer " + token_);
      call->context->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
      call->start(call);
    }
  }

  void on_done() override { relayed_->active_streams->Decrement(); }

 private:
  // One replica's ListScenes call; keeps itself alive until its OnDone.
  struct Call final : grpc::ClientUnaryReactor {
    Call(std::shared_ptr<ListScenesStream> owner, std::shared_ptr<LiveCalls> calls, std::shared_ptr<grpc::Channel> channel)
        : live(std::move(calls)), owner(std::move(owner)), stub(std::move(channel)) {}
    void start(std::shared_ptr<Call> self) {
      self_ = std::move(self);
      SLAMCAST_HAPPENS_BEFORE(this);  // gRPC runs OnDone after the call started (happens_before.h)
      const rpc::GrpcCode grpc;
      stub.PrepareUnaryCall(context.get(), kListScenes, grpc::StubOptions(), &request, &response, this);
      StartCall();
    }
    void OnDone(const grpc::Status& status) override {
      const rpc::OurCode checked;
      SLAMCAST_HAPPENS_AFTER(this);
      const std::shared_ptr<Call> self = std::move(self_);  // may destroy this after answered()
      owner->answered(*this, status);
    }

    LiveCalls::Token live;  // first: goes last
    std::shared_ptr<ListScenesStream> owner;
    grpc::GenericStub stub;
    const std::unique_ptr<grpc::ClientContext> context = rpc::new_for_grpc<grpc::ClientContext>();
    grpc::ByteBuffer request;
    grpc::ByteBuffer response;
    std::shared_ptr<Call> self_;
  };

  void answered(Call& call, const grpc::Status& status) {
    bool last = false;
    {
      std::lock_guard lock(mutex_);
      if (!status.ok() && failure_.ok()) failure_ = status;
      if (status.ok()) {
        v1::ListScenesResponse part;
        if (!part.ParseFromString(bytes_of(call.response)) && failure_.ok()) {
          failure_ = grpc::Status(grpc::StatusCode::INTERNAL, "unreadable ListScenes answer from a model server");
        }
        for (auto& scene : *part.mutable_scenes()) {
          if (scene_filter_ == "*" || scene.scene_id() == scene_filter_) *merged_.add_scenes() = std::move(scene);
        }
      }
      last = --outstanding_ == 0;
    }
    if (!last) return;
    if (!failure_.ok()) {
      relayed_->backend_errors->Increment();
      finish(failure_);
      return;
    }
    std::sort(merged_.mutable_scenes()->begin(), merged_.mutable_scenes()->end(),
              [](const v1::SceneInfo& a, const v1::SceneInfo& b) { return a.scene_id() < b.scene_id(); });
    grpc::ByteBuffer answer = buffer_of(merged_.SerializeAsString());
    relayed_->downstream_bytes->Increment(static_cast<double>(answer.Length()));
    send(std::move(answer));
    finish(grpc::Status::OK);
  }

  const RelayedService* relayed_;
  const RelaySettings* settings_;
  const std::string token_;
  std::optional<rpc::TokenError> token_error_;
  std::string scene_filter_;
  std::string request_;
  std::mutex mutex_;
  size_t outstanding_ = 0;
  grpc::Status failure_;
  v1::ListScenesResponse merged_;
};

}  // namespace

grpc::ServerGenericBidiReactor* AdminService::CreateReactor(grpc::GenericCallbackServerContext* context) {
  const std::string& method = context->method();
  if (method == kGetScene || method == kExportScene) {
    auto stream = rpc::start_stream<RelayStream>(context, relayed_, settings_, method);
    streams_->add(stream);
    stream->check_token();
    return stream.get();
  }
  if (method == kListScenes) {
    auto stream = rpc::start_stream<ListScenesStream>(context, relayed_, settings_);
    stream->check_token();
    return stream.get();
  }
  auto stream = rpc::start_stream<Unimplemented>(context);
  stream->finish(grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "the gateway does not serve " + method));
  return stream.get();
}

}  // namespace slamcast::gateway
