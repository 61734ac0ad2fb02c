#include <algorithm>
#include <cmath>

#include <spdlog/spdlog.h>

#include "handoff.h"
#include "proto_convert.h"
#include "relay.h"
#include "slamcast/rpc/scene_id.h"
#include "slamcast/rpc/status.h"
#include "streams.h"

namespace slamcast::model_server {
namespace {

constexpr size_t kMaxOverflow = 1024;
constexpr size_t kMaxSourceId = 128;
constexpr size_t kMaxDeviceName = 256;
constexpr size_t kMaxSender = 256;
// Unsynced log bytes after which the strand syncs even with more work queued.
constexpr uint64_t kSyncBytes = 16 << 20;

codec::CodecId tsdf_codec(v1::BlockCodec codec) {
  switch (codec) {
    case v1::BLOCK_CODEC_TSDF_ZSTD: return codec::CodecId::kTsdfZstd;
    case v1::BLOCK_CODEC_TSDF_SHUFFLE_ZSTD: return codec::CodecId::kTsdfShuffleZstd;
    default: throw Error(ErrorCode::kInvalidArgument, "TsdfBlocks need a TSDF block codec");
  }
}

uint64_t sequence_of(const v1::IngestRequest& request) {
  switch (request.message_case()) {
    case v1::IngestRequest::kBlocks: return request.blocks().sequence();
    case v1::IngestRequest::kRemoval: return request.removal().sequence();
    case v1::IngestRequest::kEnd: return request.end().sequence();
    case v1::IngestRequest::kClear: return request.clear().sequence();
    default: return 0;
  }
}

v1::IngestResponse error_response(ErrorCode code, const std::string& text, uint64_t request_id) {
  v1::IngestResponse response;
  auto* error = response.mutable_error();
  error->set_code(static_cast<int32_t>(rpc::to_grpc_code(code)));
  error->set_message(text);
  error->set_request_id(request_id);
  return response;
}

}  // namespace

IngestStream::IngestStream(grpc::CallbackServerContext* context, ServiceContext& service)
    : ServerBidiStream(context, rpc::QueueLimits{256, 0}), service_(service) {}

IngestStream::~IngestStream() = default;

void IngestStream::send_locked(v1::IngestResponse&& message) {
  const size_t bytes = message.ByteSizeLong();
  if (overflow_.empty()) {
    const auto result = send(std::move(message));
    if (result == rpc::SendResult::kQueued && metrics_.ingest_out) metrics_.ingest_out->Increment(static_cast<double>(bytes));
    if (result != rpc::SendResult::kFull) return;
  }
  if (overflow_.size() >= kMaxOverflow) {
    finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "the source does not read its call"));
    return;
  }
  overflow_.push_back(std::move(message));
}

void IngestStream::deliver(v1::IngestResponse&& message) {
  std::lock_guard lock(mutex_);
  if (!ready_) {
    // Viewers' requests reach the source once the strand claimed it, which is just before the
    // welcome is sent: they follow the welcome.
    before_welcome_.push_back(std::move(message));
    return;
  }
  send_locked(std::move(message));
}

void IngestStream::acknowledge(uint64_t durable) {
  std::lock_guard lock(mutex_);
  if (durable <= sent_ack_ || durable <= pending_ack_) return;
  if (!overflow_.empty()) {
    pending_ack_ = durable;
    return;
  }
  v1::IngestResponse response;
  response.mutable_ack()->set_durable_sequence(durable);
  const size_t bytes = response.ByteSizeLong();
  const auto result = send(std::move(response));
  if (result == rpc::SendResult::kQueued) {
    sent_ack_ = durable;
    if (metrics_.ingest_out) metrics_.ingest_out->Increment(static_cast<double>(bytes));
  } else if (result == rpc::SendResult::kFull) {
    pending_ack_ = durable;
  }
}

void IngestStream::on_writable() {
  std::lock_guard lock(mutex_);
  while (!overflow_.empty()) {
    const size_t bytes = overflow_.front().ByteSizeLong();
    const auto result = send(std::move(overflow_.front()));
    if (result == rpc::SendResult::kFull) return;
    if (result == rpc::SendResult::kQueued && metrics_.ingest_out) metrics_.ingest_out->Increment(static_cast<double>(bytes));
    overflow_.pop_front();
  }
  if (pending_ack_ > sent_ack_) {
    const uint64_t ack = pending_ack_;
    pending_ack_ = 0;
    acknowledge(ack);
  }
}

void IngestStream::on_message(v1::IngestRequest& request) {
  const auto received = Clock::now();
  std::shared_ptr<Scene> scene;
  {
    std::lock_guard lock(mutex_);
    if (!greeted_) {
      if (request.message_case() != v1::IngestRequest::kHello) {
        throw Error(ErrorCode::kInvalidArgument, "the first message of an Ingest call must be an IngestHello");
      }
      greeted_ = true;
      // Creating a scene writes its directory: not in a reaction.
      reads_held_ = true;
      pause_reads();
      auto self = std::static_pointer_cast<IngestStream>(shared_from_this());
      // The call's metadata is read here, in a reaction.
      service_.pool.submit([self, hello = request.hello(), token = rpc::bearer_token(*context())] {
        self->hello(hello, token);
      });
      return;
    }
    if (metrics_.ingest_in) metrics_.ingest_in->Increment(static_cast<double>(request.ByteSizeLong()));
    switch (request.message_case()) {
      case v1::IngestRequest::kBlocks:
      case v1::IngestRequest::kRemoval:
      case v1::IngestRequest::kEnd:
      case v1::IngestRequest::kClear: sequenced(request, received); return;
      default: break;
    }
    scene = scene_;
  }
  if (!scene) return;  // reads resume only once the welcome is out
  // Unsequenced messages: a bad one is answered with an Error and the call goes on. The relay
  // is called without mutex_: it delivers texture images to viewers, whose reactions deliver
  // texture and reset requests to this stream the other way round.
  try {
    switch (request.message_case()) {
      case v1::IngestRequest::kCamera: {
        const auto& camera = request.camera();
        if (!camera.has_pose()) throw Error(ErrorCode::kInvalidArgument, "CameraUpdate without pose");
        to_pose(camera.pose(), "camera.pose");
        if (camera.has_intrinsics()) to_intrinsics(camera.intrinsics(), "camera.intrinsics");
        scene->relay().update_camera(camera);
        return;
      }
      case v1::IngestRequest::kTexture: {
        auto& image = *request.mutable_texture();
        const uint64_t id = image.request_id();
        if (!scene->relay().deliver_texture(image)) {
          deliver(error_response(ErrorCode::kNotFound, "no viewer waits for texture request " + std::to_string(id), id));
        }
        return;
      }
      case v1::IngestRequest::kMoved: moved(*scene, request.moved()); return;
      case v1::IngestRequest::kHello: throw Error(ErrorCode::kInvalidArgument, "a second IngestHello in one call");
      default: throw Error(ErrorCode::kInvalidArgument, "an empty IngestRequest");
    }
  } catch (const Error& e) {
    deliver(error_response(e.code(), e.what(), 0));
  }
}

void IngestStream::hello(const v1::IngestHello& hello, const std::string& token) {
  try {
    rpc::require_valid_scene_id(hello.scene_id());
    if (service_.ingest_secret != nullptr) {
      const rpc::TokenCheck check =
          rpc::verify_token_for(*service_.ingest_secret, token, hello.scene_id(), {rpc::Role::kIngest});
      if (!check.ok()) {
        spdlog::warn("ingest of scene '{}' refused: {}", hello.scene_id(), rpc::to_string(check.error));
        finish(grpc::Status(rpc::to_grpc_code(check.error), "ingest token: " + std::string(rpc::to_string(check.error))));
        return;
      }
    }
    if (hello.source_id().empty()) throw Error(ErrorCode::kInvalidArgument, "source_id must not be empty");
    check_length(hello.source_id(), kMaxSourceId, "source_id");
    check_length(hello.device_name(), kMaxDeviceName, "device_name");
    const float voxel = hello.voxel_size();
    const float truncation = hello.truncation_distance();
    if (!std::isfinite(voxel) || voxel <= 0 || voxel > 1) {
      throw Error(ErrorCode::kInvalidArgument, "voxel_size must be in (0, 1] metres");
    }
    if (!std::isfinite(truncation) || truncation <= 0 || truncation > 10) {
      throw Error(ErrorCode::kInvalidArgument, "truncation_distance must be in (0, 10] metres");
    }
    if (hello.has_handoff()) {
      if (!hello.clears_scene()) throw Error(ErrorCode::kInvalidArgument, "a handoff hello must set clears_scene");
      if (hello.handoff().revision() == 0) throw Error(ErrorCode::kInvalidArgument, "handoff.revision must be > 0");
      check_length(hello.handoff().sender(), kMaxSender, "handoff.sender");
      // Before the scene is created here: a handoff this server must not take leaves nothing.
      const auto owner = service_.peers ? service_.peers->owner(hello.scene_id()) : std::nullopt;
      if (!owner) {
        throw Error(ErrorCode::kFailedPrecondition, service_.peers ? "this server has not resolved its --peers yet"
                                                                   : "this server has no --peers ring; it takes no handoffs");
      }
      if (*owner != service_.peers->self()) {
        throw Error(ErrorCode::kFailedPrecondition, "the ring of this server (" + service_.peers->self() +
                                                        ") gives scene '" + hello.scene_id() + "' to " + *owner);
      }
    }
    auto scene = service_.scenes.get_or_create(SceneMeta{hello.scene_id(), voxel, truncation}, hello.has_handoff());
    auto self = std::static_pointer_cast<IngestStream>(shared_from_this());
    // On the strand: ordered with the work of a call this one replaces.
    scene->post([self, scene, hello] {
      try {
        if (self->closed()) return;
        const auto metrics = self->service_.metrics.scene(scene->id());
        if (metrics.ingest_in) metrics.ingest_in->Increment(static_cast<double>(hello.ByteSizeLong()));
        const uint64_t revision = scene->revision();
        if (!self->admit(*scene, hello)) return;
        auto previous = scene->relay().claim_source(self, hello.source_id(), hello.device_name(),
                                                    self->service_.ids.next(), hello.has_handoff());
        if (previous) {
          previous->fail(grpc::Status(grpc::StatusCode::ABORTED, "replaced by a new call of the same source"));
        }
        scene->log_capture();  // the device's name (a new capture's camera is not known yet)
        const auto durable = scene->durable_sequences().find(hello.source_id());
        const uint64_t last_durable = durable == scene->durable_sequences().end() ? 0 : durable->second;
        v1::IngestResponse response;
        auto* welcome = response.mutable_welcome();
        welcome->set_last_durable_sequence(last_durable);
        welcome->set_scene_blocks(scene->tsdf_block_count());
        welcome->set_max_message_bytes(static_cast<uint64_t>(self->service_.config.flags.server.max_message_bytes));
        welcome->set_scene_revision(revision);
        if (hello.has_handoff()) {
          spdlog::info("scene {}: handoff from {} (revision {}) begins; the copy here has revision {}", scene->id(),
                       hello.handoff().sender(), hello.handoff().revision(), revision);
        }
        std::lock_guard lock(self->mutex_);
        self->scene_ = scene;
        self->source_id_ = hello.source_id();
        self->metrics_ = metrics;
        self->meta_ = SceneMeta{hello.scene_id(), hello.voxel_size(), hello.truncation_distance()};
        if (hello.has_handoff()) self->handoff_ = hello.handoff();
        self->clears_ = hello.clears_scene();
        self->expect_clear_ = hello.clears_scene() && last_durable == 0;
        self->ready_ = true;
        self->send_locked(std::move(response));
        for (auto& early : self->before_welcome_) self->send_locked(std::move(early));
        self->before_welcome_.clear();
        self->reads_held_ = false;
        self->resume_reads();
      } catch (...) {
        self->finish(rpc::to_status(std::current_exception()));
      }
    });
  } catch (...) {
    finish(rpc::to_status(std::current_exception()));
  }
}

bool IngestStream::admit(Scene& scene, const v1::IngestHello& hello) {
  if (scene.retired()) {
    // Its copy moved away while this hello was on its way: the next hello creates it anew.
    finish(grpc::Status(grpc::StatusCode::UNAVAILABLE, "scene '" + scene.id() + "' just moved away; retry"));
    return false;
  }
  const SceneState state = scene.state();
  const auto durable = scene.durable_sequences().find(hello.source_id());
  const bool fresh_source = durable == scene.durable_sequences().end() || durable->second == 0;
  if ((state.voxel_size != hello.voxel_size() || state.truncation != hello.truncation_distance()) &&
      !(hello.clears_scene() && fresh_source)) {
    finish(grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                        "scene '" + scene.id() + "' exists with voxel size " + std::to_string(state.voxel_size) +
                            " m and truncation " + std::to_string(state.truncation) + " m"));
    return false;
  }
  if (hello.has_handoff()) {
    const v1::SceneHandoff& handoff = hello.handoff();
    // Equal revisions are the same copy; only an unfinished arrival takes it again (complete).
    const bool newer = handoff.revision() > state.revision ||
                       (handoff.revision() == state.revision && state.arriving && !handoff.partial());
    if (!newer) {
      service_.metrics.handoffs_declined.Increment();
      spdlog::info("scene {}: handoff from {} refused: revision {} here, {} offered", scene.id(), handoff.sender(),
                   state.revision, handoff.revision());
      context()->AddTrailingMetadata(kRevisionMetadata, std::to_string(state.revision));
      finish(grpc::Status(grpc::StatusCode::ALREADY_EXISTS,
                          "scene '" + scene.id() + "' is held here at revision " + std::to_string(state.revision) +
                              ", not older than the handoff's " + std::to_string(handoff.revision())));
      return false;
    }
    return true;
  }
  if (state.arriving && !hello.clears_scene()) {
    // Blocks of a capture must go onto the whole handed-off model, not onto part of it.
    finish(grpc::Status(grpc::StatusCode::UNAVAILABLE, kSceneArriving));
    return false;
  }
  return true;
}

void IngestStream::update_state(Scene& scene, const v1::IngestRequest& applied) {
  SceneState next = scene.state();
  if (applied.has_clear()) {
    // The scene takes the voxel size of the call that clears it.
    expect_clear_ = false;
    if (clears_) {
      next.voxel_size = meta_.voxel_size;
      next.truncation = meta_.truncation;
    }
  }
  if (handoff_) {
    // A handoff sets the revision only once the whole copy is here.
    if (applied.has_end()) {
      next.revision = handoff_->revision();
      next.arriving = handoff_->partial();
    }
  } else if (!stamped_) {
    stamped_ = true;
    const auto now = static_cast<uint64_t>(
        std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
            .count());
    next.revision = std::max(now, next.revision + 1);
    next.arriving = false;
  }
  scene.change_state(next);
  if (handoff_ && applied.has_end()) {
    service_.metrics.handoffs_received.Increment();
    spdlog::info("scene {}: handoff from {} complete: revision {}, {} blocks{}", scene.id(), handoff_->sender(),
                 handoff_->revision(), scene.tsdf_block_count(),
                 handoff_->partial() ? " (an unfinished arrival there: it stays arriving)" : "");
  }
}

void IngestStream::sequenced(v1::IngestRequest& request, Clock::time_point received) {
  if (sequence_of(request) == 0) throw Error(ErrorCode::kInvalidArgument, "sequence numbers start at 1");
  if (request.has_blocks()) tsdf_codec(request.blocks().batch().codec());
  ++in_flight_;
  if (in_flight_ >= kMaxInFlight && !reads_held_) {
    reads_held_ = true;
    pause_reads();
  }
  auto self = std::static_pointer_cast<IngestStream>(shared_from_this());
  scene_->post([self, message = std::move(request), received]() mutable {
    try {
      self->apply(message, received);
    } catch (...) {
      self->fail(rpc::to_status(std::current_exception()));
    }
    self->job_done();
  });
}

void IngestStream::apply(v1::IngestRequest& request, Clock::time_point received) {
  // A call that ended or was replaced applies nothing more: its source resends after the
  // last durable sequence number.
  if (closed() || scene_->relay().source().get() != this) return;
  Scene& scene = *scene_;
  uint64_t& applied = scene.applied_sequences()[source_id_];
  uint64_t& durable = scene.durable_sequences()[source_id_];
  SceneStorage* storage = scene.storage();
  const uint64_t sequence = sequence_of(request);
  if (sequence <= applied) {
    // A resend after a reconnect: already applied. Make it durable if it is not yet.
    if (durable < applied && storage != nullptr) {
      storage->sync();
      for (auto& [source, value] : scene.durable_sequences()) value = scene.applied_sequences()[source];
    }
    acknowledge(std::min(durable, sequence));
    return;
  }
  if (sequence != applied + 1) {
    fail(grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                      "sequence gap: expected " + std::to_string(applied + 1) + ", got " + std::to_string(sequence)));
    return;
  }
  if (expect_clear_ && !request.has_clear()) {
    fail(grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                      "a hello with clears_scene must be followed by ClearScene (sequence " + std::to_string(sequence) +
                          " is not one)"));
    return;
  }
  try {
    if (handoff_ && request.has_clear()) {
      // From here until its end the scene is arriving: viewers wait for the whole copy rather
      // than see it arrive, and captures for their base (logged before the clear).
      SceneState arriving = scene.state();
      arriving.arriving = true;
      scene.change_state(arriving);
    }
    LogRecord record;
    record.source_id = source_id_;
    record.sequence = sequence;
    switch (request.message_case()) {
      case v1::IngestRequest::kBlocks: {
        const auto& batch = request.blocks().batch();
        const auto codec = tsdf_codec(batch.codec());
        const std::span<const uint8_t> bytes(reinterpret_cast<const uint8_t*>(batch.payload().data()),
                                             batch.payload().size());
        // Everything is checked before anything is stored.
        const codec::DecodeLimits limits{Scene::kMaxBlocksPerBatch};
        if (codec::read_batch_header(bytes, limits).codec != codec) {
          throw Error(ErrorCode::kInvalidArgument, "the payload's codec differs from BlockBatch.codec");
        }
        codec::TsdfBatch decoded = codec::decode_tsdf_batch(bytes, limits);
        if (decoded.keys.size() != batch.block_count()) {
          throw Error(ErrorCode::kInvalidArgument, "block_count " + std::to_string(batch.block_count()) +
                                                       " but the payload holds " + std::to_string(decoded.keys.size()));
        }
        scene.require_room(decoded.keys);
        record.type = LogRecord::Type::kBlocks;
        record.batch.assign(bytes.begin(), bytes.end());
        if (storage != nullptr) storage->append(record);
        if (handoff_ && scene.arriving()) {
          scene.apply_blocks_deferred(decoded.keys, decoded.blocks);  // converted once, at the end
        } else {
          scene.apply_blocks(decoded.keys, decoded.blocks);
        }
        break;
      }
      case v1::IngestRequest::kRemoval: {
        const auto& removal = request.removal();
        record.type = LogRecord::Type::kRemoval;
        record.keys.reserve(static_cast<size_t>(removal.keys_size()));
        for (uint64_t packed : removal.keys()) {
          const BlockKey key(packed);
          if (!key.valid()) throw Error(ErrorCode::kInvalidArgument, "BlockRemoval holds an invalid key");
          record.keys.push_back(key);
        }
        if (storage != nullptr) storage->append(record);
        const size_t removed = scene.apply_removal(record.keys);
        if (removal.reset_id() != 0) scene.relay().reset_done(removal.reset_id(), static_cast<uint32_t>(removed));
        break;
      }
      case v1::IngestRequest::kClear: {
        // Logged as the removal of every stored key, so that recovery (snapshot + log) needs
        // nothing new and ends the same way.
        record.type = LogRecord::Type::kRemoval;
        record.keys = scene.tsdf_keys();
        std::sort(record.keys.begin(), record.keys.end());
        if (storage != nullptr) storage->append(record);
        const size_t removed = scene.apply_removal(record.keys);
        if (handoff_) scene.restart_deferred_order();  // its blocks come in key order from here
        spdlog::info("scene {}: cleared {} blocks for source {}", scene.id(), removed, source_id_);
        break;
      }
      default:
        record.type = LogRecord::Type::kEnd;
        if (storage != nullptr) storage->append(record);
        scene.log_capture();  // the camera as the capture ended, durable with the end
        break;
    }
    update_state(scene, request);
    applied = sequence;
    service_.metrics.ingest_lag.Observe(std::chrono::duration<double>(Clock::now() - received).count());
    // Group commit: one sync when the strand has no more work queued (or much is unsynced).
    // The queued work may be jobs that apply nothing (a snapshot cut, another call's hello):
    // a commit job behind them syncs what is still unsynced then, or the last sequence would
    // wait for a message that may never come (EndOfScene is the last one).
    if (storage == nullptr) {
      durable = applied;
    } else if (scene.queued_jobs() == 0 || storage->unsynced_bytes() > kSyncBytes) {
      storage->sync();
      for (auto& [source, value] : scene.durable_sequences()) value = scene.applied_sequences()[source];
    } else {
      bool post = false;
      {
        std::lock_guard lock(mutex_);
        post = !commit_pending_;
        commit_pending_ = true;
      }
      if (post) scene.post([self = std::static_pointer_cast<IngestStream>(shared_from_this())] { self->commit(); });
    }
    acknowledge(durable);
  } catch (...) {
    fail(rpc::to_status(std::current_exception()));
  }
}

void IngestStream::moved(Scene& scene, const v1::SceneMoved& notice) {
  // In the reaction, before the half-close that follows it ends this call: the scene counts as
  // moved before another source can claim it (which clears the mark again).
  const auto viewers = scene.relay().scene_moved(this);
  if (!viewers) return;  // not the scene's source (any more)
  service_.metrics.scenes_moved.Increment();
  spdlog::info("scene {}: the capture moved to {}; {} viewers sent there, the stored model stays", scene.id(),
               notice.new_owner().empty() ? "another model server" : notice.new_owner(), *viewers);
}

void IngestStream::commit() {
  {
    std::lock_guard lock(mutex_);
    if (in_flight_ > 0) {
      // More of this call's messages wait on the strand: the last of them syncs (or posts a
      // commit again), as without other work in between.
      commit_pending_ = false;
      return;
    }
  }
  Scene& scene = *scene_;
  SceneStorage* storage = scene.storage();
  const uint64_t applied = scene.applied_sequences()[source_id_];
  const uint64_t& durable = scene.durable_sequences()[source_id_];
  try {
    if (storage != nullptr && durable < applied) {
      storage->sync();
      for (auto& [source, value] : scene.durable_sequences()) value = scene.applied_sequences()[source];
    }
    acknowledge(durable);
  } catch (...) {
    fail(rpc::to_status(std::current_exception()));
  }
  bool finish_now = false;
  {
    std::lock_guard lock(mutex_);
    commit_pending_ = false;
    finish_now = half_closed_ && in_flight_ == 0;
  }
  if (finish_now) finish(grpc::Status::OK);
}

void IngestStream::job_done() {
  bool resume = false;
  bool finish_now = false;
  {
    std::lock_guard lock(mutex_);
    --in_flight_;
    if (reads_held_ && in_flight_ < kMaxInFlight && ready_ && !half_closed_) {
      reads_held_ = false;
      resume = true;
    }
    finish_now = half_closed_ && in_flight_ == 0 && !commit_pending_;
  }
  if (finish_now) finish(grpc::Status::OK);
  if (resume) resume_reads();
}

void IngestStream::on_reads_done() {
  std::lock_guard lock(mutex_);
  if (!greeted_) {
    finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "the call ended before its IngestHello"));
    return;
  }
  half_closed_ = true;
  // Done once every message is applied and its acknowledgement is out.
  if (in_flight_ == 0 && !commit_pending_) finish(grpc::Status::OK);
}

void IngestStream::on_done() {
  std::shared_ptr<Scene> scene;
  bool handoff = false;
  {
    std::lock_guard lock(mutex_);
    scene = scene_;
    handoff = handoff_.has_value();
  }
  if (!scene) return;
  scene->relay().release_source(this);
  if (handoff) scene->touch_arrival();
  // The camera as the call left it (an end without EndOfScene), kept with the scene's data.
  scene->post([scene] {
    if (scene->retired()) return;
    try {
      scene->log_capture();
      if (scene->storage() != nullptr) scene->storage()->sync();
    } catch (const std::exception& e) {
      spdlog::warn("scene {}: the capture camera is not stored: {}", scene->id(), e.what());
    }
  });
  // The scene may be one this server holds but no longer owns: its handoff can begin.
  if (service_.handoffs != nullptr) service_.handoffs->nudge();
}

}  // namespace slamcast::model_server
