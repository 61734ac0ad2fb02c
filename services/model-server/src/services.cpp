#include "services.h"

#include <algorithm>

#include "handoff.h"
#include "locator.h"
#include "relay.h"
#include "slamcast/rpc/happens_before.h"
#include "slamcast/rpc/scene_id.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/status.h"

namespace slamcast::model_server {

grpc::ServerBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* ExploreService::Stream(
    grpc::CallbackServerContext* ctx) {
  auto stream = rpc::start_stream<ExploreStream>(ctx, context_);
  streams_.add(stream);
  return stream.get();
}

grpc::ServerBidiReactor<v1::IngestRequest, v1::IngestResponse>* IngestService::Stream(grpc::CallbackServerContext* ctx) {
  auto stream = rpc::start_stream<IngestStream>(ctx, context_);
  streams_.add(stream);
  return stream.get();
}

namespace {

// Where Ingest tokens are checked, a peer's calls need one for the scene (or "*").
void check_ingest_token(const ServiceContext& context, const grpc::CallbackServerContext& call,
                        const std::string& scene) {
  if (context.ingest_secret == nullptr) return;
  const rpc::TokenCheck check = rpc::verify_token_for(*context.ingest_secret, rpc::bearer_token(call), scene,
                                                      {rpc::Role::kIngest});
  if (!check.ok()) {
    throw Error(rpc::to_error_code(rpc::to_grpc_code(check.error)),
                "ingest token: " + std::string(rpc::to_string(check.error)));
  }
}

}  // namespace

grpc::ServerUnaryReactor* IngestService::FindScene(grpc::CallbackServerContext* ctx, const v1::FindSceneRequest* request,
                                                   v1::FindSceneResponse* response) {
  const rpc::HandlerScope handler;
  auto* reactor = ctx->DefaultReactor();
  try {
    rpc::require_valid_scene_id(request->scene_id());
    check_ingest_token(context_, *ctx, request->scene_id());
    const auto scene = context_.scenes.find(request->scene_id());
    if (scene && !scene->retired()) {
      const SceneState state = scene->state();
      const auto owner = context_.peers ? context_.peers->owner(scene->id()) : std::nullopt;
      const bool capture = scene->relay().capture_active();
      response->set_held(true);
      response->set_revision(state.revision);
      response->set_arriving(state.arriving);
      response->set_capture_active(capture);
      response->set_tsdf_blocks(scene->tsdf_block_count());
      response->set_owned(owner && *owner == context_.peers->self());
      // A viewer waits for it elsewhere: if it is to be handed off, that one goes first.
      if (!response->owned() && !capture && context_.handoffs != nullptr) context_.handoffs->prefer(scene->id());
    }
    reactor->Finish(grpc::Status::OK);
  } catch (...) {
    reactor->Finish(rpc::to_status(std::current_exception()));
  }
  return reactor;
}

grpc::ServerUnaryReactor* IngestService::AnnounceHandoffs(grpc::CallbackServerContext* ctx,
                                                          const v1::AnnounceHandoffsRequest* request,
                                                          v1::AnnounceHandoffsResponse* response) {
  const rpc::HandlerScope handler;
  auto* reactor = ctx->DefaultReactor();
  try {
    if (context_.locator == nullptr) {
      throw Error(ErrorCode::kFailedPrecondition, "this server has no --peers ring; it takes no handoffs");
    }
    for (const auto& handoff : request->handoffs()) {
      rpc::require_valid_scene_id(handoff.scene_id());
      check_ingest_token(context_, *ctx, handoff.scene_id());
    }
    response->set_accepted(static_cast<uint32_t>(context_.locator->announce(*request)));
    reactor->Finish(grpc::Status::OK);
  } catch (...) {
    reactor->Finish(rpc::to_status(std::current_exception()));
  }
  return reactor;
}

namespace {

void describe(Scene& scene, const ServerConfig& config, v1::SceneInfo& info) {
  info.set_scene_id(scene.id());
  const SceneState state = scene.state();
  info.set_voxel_size(state.voxel_size);
  info.set_truncation_distance(state.truncation);
  info.set_revision(state.revision);
  info.set_arriving(state.arriving);
  info.set_device_name(scene.relay().device_name());
  info.set_tsdf_blocks(scene.tsdf_block_count());
  info.set_mc_blocks(scene.surface_block_count());
  info.set_model_version(scene.model_version());
  const auto now = Clock::now();
  uint32_t connected = 0, resumable = 0;
  for (const auto& session : scene.sessions()) {
    if (session->attached()) {
      ++connected;
    } else if (!session->expired(now, config.session_ttl)) {
      ++resumable;
    }
  }
  info.set_connected_sessions(connected);
  info.set_resumable_sessions(resumable);
  info.set_capture_active(scene.relay().capture_active());
  info.set_stored_bytes(scene.storage() ? scene.storage()->stored_bytes() : 0);
}

// Streams a scene's blocks in key order; each batch is encoded on the pool, one write at a time.
// Its state is guarded by mutex_; gRPC hands the new reactor to its threads in uninstrumented
// code, hence the annotations (happens_before.h).
class ExportReactor final : public grpc::ServerWriteReactor<v1::BlockBatch> {
 public:
  ExportReactor(ServiceContext& context, std::shared_ptr<Scene> scene, const v1::ExportSceneRequest& request)
      : context_(context), scene_(std::move(scene)) {
    kind_ = request.kind() == v1::BLOCK_KIND_UNSPECIFIED ? v1::BLOCK_KIND_MC : request.kind();
    if (kind_ != v1::BLOCK_KIND_TSDF && kind_ != v1::BLOCK_KIND_MC) {
      throw Error(ErrorCode::kInvalidArgument, "unknown block kind");
    }
    const bool tsdf = kind_ == v1::BLOCK_KIND_TSDF;
    switch (request.codec()) {
      case v1::BLOCK_CODEC_UNSPECIFIED:
        codec_ = tsdf ? codec::CodecId::kTsdfShuffleZstd : codec::CodecId::kMcCompact;
        break;
      case v1::BLOCK_CODEC_TSDF_ZSTD: codec_ = codec::CodecId::kTsdfZstd; break;
      case v1::BLOCK_CODEC_TSDF_SHUFFLE_ZSTD: codec_ = codec::CodecId::kTsdfShuffleZstd; break;
      case v1::BLOCK_CODEC_MC_ZSTD: codec_ = codec::CodecId::kMcZstd; break;
      case v1::BLOCK_CODEC_MC_COMPACT: codec_ = codec::CodecId::kMcCompact; break;
      default: throw Error(ErrorCode::kInvalidArgument, "unknown codec");
    }
    if ((codec::voxel_kind(codec_) == codec::VoxelKind::kTsdf) != tsdf) {
      throw Error(ErrorCode::kInvalidArgument, "the codec does not fit the block kind");
    }
    batch_blocks_ = request.max_blocks_per_batch() == 0 ? 1024u
                                                        : std::min(request.max_blocks_per_batch(), codec::kDefaultMaxBlocks);
    keys_ = tsdf ? scene_->tsdf_keys() : scene_->surface_keys();
    std::sort(keys_.begin(), keys_.end());
  }

  void begin(std::shared_ptr<ExportReactor> self) {
    self_ = std::move(self);
    std::lock_guard lock(mutex_);
    SLAMCAST_HAPPENS_BEFORE(this);
    build_locked();
  }

  void OnWriteDone(bool ok) override {
    SLAMCAST_HAPPENS_AFTER(this);
    std::lock_guard lock(mutex_);
    writing_ = false;
    if (!ok || cancelled_) {
      finish_locked(grpc::Status(grpc::StatusCode::CANCELLED, "cancelled"));
      return;
    }
    build_locked();
  }
  void OnCancel() override {
    SLAMCAST_HAPPENS_AFTER(this);
    std::lock_guard lock(mutex_);
    cancelled_ = true;
    if (!writing_ && !building_) finish_locked(grpc::Status(grpc::StatusCode::CANCELLED, "cancelled"));
  }
  void OnDone() override {
    SLAMCAST_HAPPENS_AFTER(this);
    std::shared_ptr<ExportReactor> self;
    {
      std::lock_guard lock(mutex_);
      self = std::move(self_);
    }
    self.reset();  // may destroy this: nothing of it may be used after
    SLAMCAST_HAPPENS_BEFORE(&rpc::detail::calls_done_key);
  }

 private:
  void finish_locked(const grpc::Status& status) {
    if (finished_) return;
    finished_ = true;
    const rpc::GrpcCode grpc;
    Finish(status);
  }

  void build_locked() {
    if (next_ >= keys_.size()) {
      finish_locked(grpc::Status::OK);
      return;
    }
    building_ = true;
    context_.pool.submit([this, self = self_] {
      v1::BlockBatch batch;
      grpc::Status status;
      try {
        make(batch);
      } catch (...) {
        status = rpc::to_status(std::current_exception());
      }
      std::lock_guard lock(mutex_);
      building_ = false;
      if (cancelled_) {
        finish_locked(grpc::Status(grpc::StatusCode::CANCELLED, "cancelled"));
      } else if (!status.ok()) {
        finish_locked(status);
      } else {
        current_ = std::move(batch);
        writing_ = true;
        const rpc::GrpcCode grpc;
        StartWrite(&current_);
      }
    });
  }

  void make(v1::BlockBatch& batch) {
    std::vector<BlockKey> keys;
    std::vector<uint8_t> bytes;
    if (kind_ == v1::BLOCK_KIND_TSDF) {
      std::vector<TsdfBlock> blocks;
      TsdfBlock block;
      for (; next_ < keys_.size() && keys.size() < batch_blocks_; ++next_) {
        if (!scene_->copy_tsdf_block(keys_[next_], block)) continue;  // removed meanwhile
        keys.push_back(keys_[next_]);
        blocks.push_back(block);
      }
      bytes = codec::encode_tsdf_batch(codec_, keys, blocks);
    } else {
      std::vector<McBlock> blocks;
      for (; next_ < keys_.size() && keys.size() < batch_blocks_; ++next_) {
        const auto record = scene_->mc_record(keys_[next_]);
        if (!record || !record->surface()) continue;
        keys.push_back(keys_[next_]);
        blocks.push_back(record->block());
      }
      bytes = codec::encode_mc_batch(codec_, keys, blocks);
    }
    batch.set_codec(static_cast<v1::BlockCodec>(codec_));
    batch.set_payload(bytes.data(), bytes.size());
    batch.set_block_count(static_cast<uint32_t>(keys.size()));
  }

  ServiceContext& context_;
  std::shared_ptr<Scene> scene_;
  v1::BlockKind kind_;
  codec::CodecId codec_ = codec::CodecId::kMcCompact;
  uint32_t batch_blocks_ = 1024;
  std::vector<BlockKey> keys_;
  size_t next_ = 0;
  std::recursive_mutex mutex_;
  bool writing_ = false;
  bool building_ = false;
  bool cancelled_ = false;
  bool finished_ = false;
  v1::BlockBatch current_;
  std::shared_ptr<ExportReactor> self_;
};

// A write reactor that only reports an error.
class FailedWrite final : public grpc::ServerWriteReactor<v1::BlockBatch> {
 public:
  explicit FailedWrite(const grpc::Status& status) {
    SLAMCAST_HAPPENS_BEFORE(this);
    const rpc::GrpcCode grpc;
    Finish(status);
  }
  void OnDone() override {
    SLAMCAST_HAPPENS_AFTER(this);
    delete this;
    SLAMCAST_HAPPENS_BEFORE(&rpc::detail::calls_done_key);
  }
};

}  // namespace

grpc::ServerUnaryReactor* AdminService::ListScenes(grpc::CallbackServerContext* ctx, const v1::ListScenesRequest*,
                                                   v1::ListScenesResponse* response) {
  const rpc::HandlerScope handler;
  auto* reactor = ctx->DefaultReactor();
  for (const auto& scene : context_.scenes.all()) describe(*scene, context_.config, *response->add_scenes());
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

grpc::ServerUnaryReactor* AdminService::GetScene(grpc::CallbackServerContext* ctx, const v1::GetSceneRequest* request,
                                                 v1::SceneInfo* response) {
  const rpc::HandlerScope handler;
  auto* reactor = ctx->DefaultReactor();
  try {
    rpc::require_valid_scene_id(request->scene_id());
    const auto scene = context_.scenes.find(request->scene_id());
    if (!scene) throw Error(ErrorCode::kNotFound, "scene '" + request->scene_id() + "' is not held by this server");
    describe(*scene, context_.config, *response);
    reactor->Finish(grpc::Status::OK);
  } catch (...) {
    reactor->Finish(rpc::to_status(std::current_exception()));
  }
  return reactor;
}

grpc::ServerWriteReactor<v1::BlockBatch>* AdminService::ExportScene(grpc::CallbackServerContext*,
                                                                    const v1::ExportSceneRequest* request) {
  const rpc::HandlerScope handler;
  try {
    rpc::require_valid_scene_id(request->scene_id());
    auto scene = context_.scenes.find(request->scene_id());
    if (!scene) throw Error(ErrorCode::kNotFound, "scene '" + request->scene_id() + "' is not held by this server");
    auto reactor = std::make_shared<ExportReactor>(context_, std::move(scene), *request);
    reactor->begin(reactor);
    return reactor.get();
  } catch (...) {
    return new FailedWrite(rpc::to_status(std::current_exception()));
  }
}

}  // namespace slamcast::model_server
