#include <spdlog/spdlog.h>

#include "locator.h"
#include "proto_convert.h"
#include "relay.h"
#include "slamcast/rpc/scene_id.h"
#include "slamcast/rpc/status.h"
#include "streams.h"

namespace slamcast::model_server {
namespace {

// Messages that must arrive but find the queue full wait here; a viewer that lets this many
// pile up does not read its call and is dropped.
constexpr size_t kMaxOverflow = 256;
constexpr size_t kMaxClientName = 256;
constexpr size_t kMaxSessionId = 64;

Strategy to_strategy(v1::RequestStrategy strategy) {
  switch (strategy) {
    case v1::REQUEST_STRATEGY_UNSPECIFIED:
    case v1::REQUEST_STRATEGY_GENERATION_ORDER: return Strategy::kGenerationOrder;
    case v1::REQUEST_STRATEGY_VISIBLE_FIRST: return Strategy::kVisibleFirst;
    case v1::REQUEST_STRATEGY_RANDOM: return Strategy::kRandom;
    default: throw Error(ErrorCode::kInvalidArgument, "unknown request strategy " + std::to_string(strategy));
  }
}

v1::BlockCodec to_proto(codec::CodecId codec) {
  return codec == codec::CodecId::kMcZstd ? v1::BLOCK_CODEC_MC_ZSTD : v1::BLOCK_CODEC_MC_COMPACT;
}

}  // namespace

ExploreStream::ExploreStream(grpc::CallbackServerContext* context, ServiceContext& service)
    : ServerBidiStream(context, rpc::QueueLimits{service.config.stream_queue_messages, service.config.stream_queue_bytes}),
      service_(service) {}

ExploreStream::~ExploreStream() = default;

v1::ExploreResponse ExploreStream::error_message(ErrorCode code, const std::string& text, uint64_t request_id) {
  v1::ExploreResponse response;
  auto* error = response.mutable_error();
  error->set_code(static_cast<int32_t>(rpc::to_grpc_code(code)));
  error->set_message(text);
  error->set_request_id(request_id);
  return response;
}

bool ExploreStream::send_counted(v1::ExploreResponse& message, rpc::SendResult* result) {
  const size_t bytes = message.ByteSizeLong();
  const uint32_t blocks = message.has_blocks() ? message.blocks().blocks().block_count() : 0;
  *result = send(std::move(message));
  if (*result != rpc::SendResult::kQueued) return false;
  if (metrics_.explore_out) metrics_.explore_out->Increment(static_cast<double>(bytes));
  if (blocks > 0) service_.metrics.blocks_sent.Increment(blocks);
  return true;
}

void ExploreStream::deliver(v1::ExploreResponse&& message) {
  std::lock_guard lock(mutex_);
  if (overflow_.empty()) {
    rpc::SendResult result;
    send_counted(message, &result);
    if (result != rpc::SendResult::kFull) return;
  }
  if (overflow_.size() >= kMaxOverflow) {
    finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "the viewer does not read its call"));
    return;
  }
  overflow_.push_back(std::move(message));
}

bool ExploreStream::offer(v1::ExploreResponse&& message) {
  std::lock_guard lock(mutex_);
  if (!ready_ || !overflow_.empty() || parked_) return false;
  rpc::SendResult result;
  return send_counted(message, &result);
}

void ExploreStream::on_message(v1::ExploreRequest& request) {
  const auto received = Clock::now();
  std::shared_ptr<Scene> scene;
  std::string name;
  {
    std::lock_guard lock(mutex_);
    if (!greeted_) {
      if (request.message_case() != v1::ExploreRequest::kHello) {
        throw Error(ErrorCode::kInvalidArgument, "the first message of an Explore call must be an ExploreHello");
      }
      greeted_ = true;
      // Creating a session fills its set with the whole model: not in a reaction.
      reads_held_ = true;
      pause_reads();
      auto self = std::static_pointer_cast<ExploreStream>(shared_from_this());
      service_.pool.submit([self, hello = request.hello()] { self->hello(hello); });
      return;
    }
    if (metrics_.explore_in) metrics_.explore_in->Increment(static_cast<double>(request.ByteSizeLong()));
    if (request.message_case() == v1::ExploreRequest::kBlockRequest) {
      handle(*request.mutable_block_request(), received);
      return;
    }
    scene = scene_;
    name = name_;
  }
  if (!scene) return;  // reads resume only once the welcome is out
  // The relay is called without mutex_: it delivers to the capture source, whose reactions
  // deliver to viewers (texture images); holding our lock across that would invert the order.
  auto self = std::static_pointer_cast<ExploreStream>(shared_from_this());
  try {
    switch (request.message_case()) {
      case v1::ExploreRequest::kPose: {
        const auto& pose = request.pose();
        if (!pose.has_pose()) throw Error(ErrorCode::kInvalidArgument, "ViewerPose without pose");
        to_pose(pose.pose(), "pose.pose");
        if (pose.has_intrinsics()) to_intrinsics(pose.intrinsics(), "pose.intrinsics");
        scene->relay().viewer_pose(peer_id_, pose);
        return;
      }
      case v1::ExploreRequest::kTextureRequest:
        scene->relay().request_texture(self, name, request.texture_request().request_id());
        return;
      case v1::ExploreRequest::kReset:
        check_region(request.reset().region());
        scene->relay().request_reset(self, name, request.reset());
        return;
      case v1::ExploreRequest::kHello: throw Error(ErrorCode::kInvalidArgument, "a second ExploreHello in one call");
      default: throw Error(ErrorCode::kInvalidArgument, "an empty ExploreRequest");
    }
  } catch (const Error& e) {
    // One bad message: answered, the call goes on.
    uint64_t id = 0;
    if (request.has_texture_request()) id = request.texture_request().request_id();
    if (request.has_reset()) id = request.reset().request_id();
    deliver(error_message(e.code(), e.what(), id));
  }
}

void ExploreStream::on_reads_done() {
  std::lock_guard lock(mutex_);
  // A call without a hello (or whose first message did not parse) was never a session.
  finish(greeted_ ? grpc::Status::OK
                  : grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "the call ended before its ExploreHello"));
}

void ExploreStream::hello(const v1::ExploreHello& hello) {
  try {
    rpc::require_valid_scene_id(hello.scene_id());
    check_length(hello.session_id(), kMaxSessionId, "session_id");
    check_length(hello.client_name(), kMaxClientName, "client_name");
    codec::CodecId codec = service_.config.codec;
    switch (hello.preferred_codec()) {
      case v1::BLOCK_CODEC_UNSPECIFIED: break;
      case v1::BLOCK_CODEC_MC_COMPACT: codec = codec::CodecId::kMcCompact; break;
      case v1::BLOCK_CODEC_MC_ZSTD: codec = codec::CodecId::kMcZstd; break;
      default: throw Error(ErrorCode::kInvalidArgument, "preferred_codec must be an MC block codec");
    }
    // The paper's way compresses whole batches with mc-zstd.
    if (!service_.config.compress_once) codec = codec::CodecId::kMcZstd;
    auto scene = service_.scenes.find(hello.scene_id());
    if (!scene) {
      if (service_.scenes.moved_away(hello.scene_id())) throw Error(ErrorCode::kUnavailable, kSceneMoved);
      if (service_.locator != nullptr) {
        // Perhaps on its way here, or held by another server of the ring: the answer decides.
        auto self = std::static_pointer_cast<ExploreStream>(shared_from_this());
        service_.locator->locate(hello.scene_id(), [self](const grpc::Status& status) { self->finish(status); });
        return;
      }
      throw Error(ErrorCode::kNotFound, "scene '" + hello.scene_id() + "' is not held by this server");
    }
    if (const char* away = scene->relay().away()) throw Error(ErrorCode::kUnavailable, away);
    const auto metrics = service_.metrics.scene(scene->id());
    if (metrics.explore_in) metrics.explore_in->Increment(static_cast<double>(hello.ByteSizeLong()));

    const auto now = Clock::now();
    auto self = std::static_pointer_cast<ExploreStream>(shared_from_this());
    std::shared_ptr<Session> session;
    std::shared_ptr<ExploreStream> previous;
    if (!hello.session_id().empty()) {
      session = scene->find_session(hello.session_id());
      if (session && session->retire_if_expired(now, service_.config.session_ttl)) {
        scene->remove_session(session->id());
        session.reset();
      }
      // Housekeeping may have retired it since it was found: then it starts fresh too.
      if (session && !session->attach(self, previous)) session.reset();
    }
    const bool resumed = session != nullptr;
    while (!session) {
      session = scene->create_session(service_.ids.session_id(), service_.ids.next());
      if (!session->attach(self, previous)) session.reset();  // only with a TTL shorter than the fill
    }
    if (previous) previous->finish(grpc::Status(grpc::StatusCode::ABORTED, "the session was resumed by another call"));
    if (resumed) {
      // Batches the client did not confirm may have been lost with the old connection.
      std::lock_guard take(session->take_mutex());
      const auto keys = session->take_unacknowledged(hello.acknowledged_batch());
      scene->requeue(*session, keys);
    }

    v1::ExploreResponse response;
    auto* welcome = response.mutable_welcome();
    welcome->set_session_id(session->id());
    welcome->set_resumed(resumed);
    welcome->set_peer_id(session->peer_id());
    welcome->set_codec(to_proto(codec));
    const float voxel_size = scene->voxel_size();
    welcome->set_voxel_size(voxel_size);
    welcome->set_model_blocks(scene->surface_block_count());
    welcome->set_pending_blocks(session->pending().size());
    welcome->set_model_version(scene->model_version());
    welcome->set_capture_active(scene->relay().capture_active());
    auto* limits = welcome->mutable_limits();
    limits->set_max_blocks_per_request(service_.config.max_request_blocks);
    limits->set_max_message_bytes(static_cast<uint64_t>(service_.config.flags.server.max_message_bytes));
    limits->set_max_requests_per_second(0);

    std::lock_guard lock(mutex_);
    if (closed()) {
      session->detach(this, now);
      return;
    }
    scene_ = scene;
    session_ = session;
    metrics_ = metrics;
    codec_ = codec;
    name_ = hello.client_name();
    peer_id_ = session->peer_id();
    scene_->use_codec(codec_, +1);
    if (const char* away = scene_->relay().viewer_joined(peer_id_, name_, self)) {
      // The scene moved away (or started arriving) since the check above; on_done detaches
      // the session.
      finish(grpc::Status(grpc::StatusCode::UNAVAILABLE, away));
      return;
    }
    if (scene_->voxel_size() != voxel_size) {
      // Re-created since the welcome was made: its blocks would be of the old size.
      finish(grpc::Status(grpc::StatusCode::UNAVAILABLE, kSceneRecreated));
      return;
    }
    ready_ = true;
    deliver(std::move(response));
    serve_waiting_locked();
    if (!busy_ && reads_held_) {
      reads_held_ = false;
      resume_reads();
    }
  } catch (...) {
    finish(rpc::to_status(std::current_exception()));
  }
}

void ExploreStream::handle(v1::BlockRequest& request, Clock::time_point received) {
  if (busy_ || !ready_) {
    waiting_.push_back(Queued{std::move(request), received});
    if (!reads_held_) {
      reads_held_ = true;
      pause_reads();
    }
    return;
  }
  serve_locked(request, received);
}

void ExploreStream::serve_locked(const v1::BlockRequest& request, Clock::time_point received) {
  if (service_.config.compress_once) {
    v1::ExploreResponse message;
    try {
      message = make_batch(request);
    } catch (const Error& e) {
      message = error_message(e.code(), e.what(), request.request_id());
    }
    emit_locked(std::move(message), received);
    return;
  }
  // Per-request compression is heavy: on the pool, with reads held until it is sent.
  busy_ = true;
  if (!reads_held_) {
    reads_held_ = true;
    pause_reads();
  }
  auto self = std::static_pointer_cast<ExploreStream>(shared_from_this());
  service_.pool.submit([self, request, received] {
    v1::ExploreResponse message;
    try {
      message = self->make_batch(request);
    } catch (const Error& e) {
      message = error_message(e.code(), e.what(), request.request_id());
    }
    std::lock_guard lock(self->mutex_);
    self->busy_ = false;
    self->emit_locked(std::move(message), received);
    self->serve_waiting_locked();
    if (!self->busy_ && self->reads_held_) {
      self->reads_held_ = false;
      self->resume_reads();
    }
  });
}

void ExploreStream::emit_locked(v1::ExploreResponse&& message, Clock::time_point received) {
  rpc::SendResult result;
  if (send_counted(message, &result)) {
    service_.metrics.request_latency.Observe(std::chrono::duration<double>(Clock::now() - received).count());
    return;
  }
  if (result == rpc::SendResult::kFull) {
    parked_.emplace(std::move(message), received);
    busy_ = true;
    if (!reads_held_) {
      reads_held_ = true;
      pause_reads();
    }
  }
}

void ExploreStream::serve_waiting_locked() {
  while (!busy_ && !waiting_.empty()) {
    Queued next = std::move(waiting_.front());
    waiting_.pop_front();
    serve_locked(next.request, next.received);
  }
}

void ExploreStream::on_writable() {
  std::lock_guard lock(mutex_);
  while (!overflow_.empty()) {
    rpc::SendResult result;
    send_counted(overflow_.front(), &result);
    if (result == rpc::SendResult::kFull) return;
    overflow_.pop_front();
  }
  if (parked_) {
    rpc::SendResult result;
    const auto received = parked_->second;
    if (send_counted(parked_->first, &result)) {
      service_.metrics.request_latency.Observe(std::chrono::duration<double>(Clock::now() - received).count());
    } else if (result == rpc::SendResult::kFull) {
      return;
    }
    parked_.reset();
    busy_ = false;
  }
  serve_waiting_locked();
  if (!busy_ && ready_ && reads_held_) {
    reads_held_ = false;
    resume_reads();
  }
}

v1::ExploreResponse ExploreStream::make_batch(const v1::BlockRequest& request) {
  if (request.max_blocks() == 0) throw Error(ErrorCode::kInvalidArgument, "max_blocks must be at least 1");
  if (request.max_blocks() > service_.config.max_request_blocks) {
    throw Error(ErrorCode::kResourceExhausted, "max_blocks " + std::to_string(request.max_blocks()) +
                                                   " is over the server's limit of " +
                                                   std::to_string(service_.config.max_request_blocks));
  }
  const Strategy strategy = to_strategy(request.strategy());
  std::optional<BlockFrustum> view;
  if (strategy == Strategy::kVisibleFirst) {
    if (!request.has_view()) throw Error(ErrorCode::kInvalidArgument, "visible-first requests need a view");
    view.emplace(to_frustum(request.view(), scene_->voxel_size()));
  }
  session_->acknowledge(request.acknowledged_batch());

  Session& session = *session_;
  std::lock_guard take(session.take_mutex());
  std::vector<BlockKey> keys = scene_->take_keys(session, request.max_blocks(), strategy, view ? &*view : nullptr);

  v1::ExploreResponse response;
  auto* batch = response.mutable_blocks();
  batch->set_request_id(request.request_id());
  std::vector<BlockKey> delivered;
  delivered.reserve(keys.size());
  std::vector<std::shared_ptr<const McRecord>> records;
  records.reserve(keys.size());
  for (BlockKey key : keys) {
    auto record = scene_->mc_record(key);
    if (record && record->surface()) {
      records.push_back(std::move(record));
      delivered.push_back(key);
    } else if (!record || record->surface_until() > session.base_version()) {
      // Gone, or no surface left: the session may hold an older version with one.
      batch->add_removed_keys(key.packed());
      delivered.push_back(key);
    }
  }
  auto* blocks = batch->mutable_blocks();
  blocks->set_codec(to_proto(codec_));
  blocks->set_block_count(static_cast<uint32_t>(records.size()));
  if (service_.config.compress_once) {
    codec::BatchBuilder builder(codec_);
    for (const auto& record : records) builder.add(record->key(), record->payload(codec_));
    thread_local std::vector<uint8_t> bytes;
    builder.finish(bytes);
    blocks->set_payload(bytes.data(), bytes.size());
  } else {
    std::vector<BlockKey> block_keys;
    std::vector<McBlock> mc_blocks;
    block_keys.reserve(records.size());
    mc_blocks.reserve(records.size());
    for (const auto& record : records) {
      block_keys.push_back(record->key());
      mc_blocks.push_back(record->block());
    }
    codec::EncodeOptions options;
    options.layout = codec::BatchLayout::kWholeBatch;
    const auto bytes = codec::encode_mc_batch(codec::CodecId::kMcZstd, block_keys, mc_blocks, options);
    blocks->set_payload(bytes.data(), bytes.size());
  }
  if (closed()) {
    // Nobody will receive it: the blocks stay the session's.
    scene_->requeue(session, keys);
    throw Error(ErrorCode::kUnavailable, "the call ended");
  }
  if (!delivered.empty()) batch->set_batch_sequence(session.record_batch(std::move(delivered)));
  const size_t pending = session.pending().size();
  const bool capture = scene_->relay().capture_active();
  batch->set_pending_blocks(pending);
  batch->set_model_blocks(scene_->surface_block_count());
  batch->set_model_version(scene_->model_version());
  batch->set_capture_active(capture);
  batch->set_complete(pending == 0 && !capture);
  return response;
}

void ExploreStream::on_done() {
  std::lock_guard lock(mutex_);
  if (!session_) return;
  session_->detach(this, Clock::now());
  scene_->relay().viewer_left(peer_id_, this);
  scene_->use_codec(codec_, -1);
}

}  // namespace slamcast::model_server
