#include "session.h"

#include <algorithm>
#include <span>

#include <spdlog/spdlog.h>

#include "capture_stream.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/core/timer.h"
#include "slamcast/reconstruction/block_region.h"
#include "slamcast/rpc/proto_convert.h"
#include "slamcast/rpc/status.h"

namespace slamcast::reconstruction {
namespace {

constexpr auto kRoomPoll = std::chrono::milliseconds(20);
constexpr auto kDurablePoll = std::chrono::milliseconds(200);
constexpr auto kCloseTimeout = std::chrono::seconds(5);
// How long an old owner gets to take the SceneMoved notice and end its call.
constexpr auto kLeaveTimeout = std::chrono::seconds(2);
constexpr size_t kMaxLatencySamples = 1 << 20;

double seconds_between(Clock::time_point from, Clock::time_point to) {
  return std::chrono::duration<double>(to - from).count();
}

v1::BlockCodec proto_codec(codec::CodecId codec) {
  return codec == codec::CodecId::kTsdfZstd ? v1::BLOCK_CODEC_TSDF_ZSTD : v1::BLOCK_CODEC_TSDF_SHUFFLE_ZSTD;
}

v1::TrackingState tracking_of(fusion::TrackingState state, bool provided) {
  switch (state) {
    case fusion::TrackingState::kGiven: return provided ? v1::TRACKING_STATE_PROVIDED : v1::TRACKING_STATE_TRACKING;
    case fusion::TrackingState::kInitial:
    case fusion::TrackingState::kTracked: return v1::TRACKING_STATE_TRACKING;
    case fusion::TrackingState::kLost: return v1::TRACKING_STATE_LOST;
  }
  return v1::TRACKING_STATE_UNSPECIFIED;
}

void set_error(v1::Error* error, grpc::StatusCode code, const std::string& message, uint64_t id) {
  error->set_code(static_cast<int32_t>(code));
  error->set_message(message);
  error->set_request_id(id);
}

}  // namespace

CaptureSession::CaptureSession(SessionParams params, const ReconstructionConfig& config, ServiceMetrics& metrics)
    : params_(std::move(params)),
      config_(config),
      metrics_(metrics),
      backend_(backend_label(params_.cuda_device)),
      owner_(params_.model_server_address) {}

CaptureSession::~CaptureSession() {
  stop();
  if (fusion_thread_.joinable()) fusion_thread_.join();
  if (stream_thread_.joinable()) stream_thread_.join();
  std::vector<std::thread> departures;
  {
    std::lock_guard lock(uplink_mutex_);
    departures.swap(departures_);
  }
  for (auto& departure : departures) departure.join();
}

std::shared_ptr<IngestUplink> CaptureSession::make_uplink(uint64_t epoch, std::shared_ptr<grpc::Channel> channel) {
  IngestUplink::Options options;
  auto& hello = options.hello;
  hello.set_scene_id(params_.hello.scene_id());
  hello.set_source_id(epoch == 0 ? params_.id : params_.id + ".moved-" + std::to_string(epoch));
  hello.set_voxel_size(params_.fusion.voxel_size);
  hello.set_truncation_distance(params_.fusion.truncation);
  hello.set_device_name(params_.hello.device_name());
  // A new owner's call starts with ClearScene (move_to): a stale copy there at another voxel
  // size is replaced rather than refused.
  hello.set_clears_scene(epoch > 0);
  options.channel = std::move(channel);
  options.max_unacked_bytes = config_.max_unacked_bytes;
  options.backoff.initial = config_.reconnect_initial;
  options.backoff.max = config_.reconnect_max;
  IngestUplink::Handlers handlers;
  std::weak_ptr<CaptureSession> weak = weak_from_this();
  handlers.texture_request = [weak](const v1::TextureRequest& r) {
    if (auto s = weak.lock()) s->on_texture_request(r);
  };
  handlers.reset_request = [weak](const v1::ResetRequest& r) {
    if (auto s = weak.lock()) s->on_reset_request(r);
  };
  // An uplink that has left (the scene moved on) neither acknowledges nor ends the session.
  handlers.acknowledged = [weak, epoch](uint64_t durable) {
    if (auto s = weak.lock()) s->on_acknowledged(epoch, durable);
  };
  handlers.failed = [weak, epoch](const grpc::Status& status) {
    if (auto s = weak.lock(); s && s->epoch() == epoch) s->on_uplink_failed(status);
  };
  ServiceMetrics* metrics = &metrics_;
  handlers.sent_bytes = [metrics](uint64_t bytes) { metrics->sent_bytes.Increment(static_cast<double>(bytes)); };
  handlers.reconnected = [weak, metrics] {
    metrics->reconnects.Increment();
    if (auto s = weak.lock()) s->reconnects_.fetch_add(1);
  };
  return std::make_shared<IngestUplink>(std::move(options), std::move(handlers));
}

std::shared_ptr<IngestUplink> CaptureSession::uplink() const {
  std::lock_guard lock(uplink_mutex_);
  return uplink_;
}

uint64_t CaptureSession::epoch() const {
  std::lock_guard lock(uplink_mutex_);
  return epoch_;
}

std::string CaptureSession::model_server() const {
  std::lock_guard lock(uplink_mutex_);
  return owner_;
}

void CaptureSession::start(std::shared_ptr<CaptureStream> call, std::function<void(const grpc::Status&)> ready) {
  {
    std::lock_guard lock(mutex_);
    call_ = std::move(call);
    ready_ = std::move(ready);
  }
  {
    std::lock_guard lock(uplink_mutex_);
    // A move before the start already chose the channel (and the epoch).
    if (!uplink_) uplink_ = make_uplink(epoch_, params_.model_server);
  }
  fusion_thread_ = std::thread([this] { fusion_loop(); });
}

bool CaptureSession::move_to(const std::string& address, std::shared_ptr<grpc::Channel> channel) {
  if (done()) return false;
  std::optional<v1::CameraUpdate> camera;
  {
    std::lock_guard lock(mutex_);
    camera = last_camera_;
  }
  std::shared_ptr<IngestUplink> old;
  uint64_t epoch = 0;
  {
    // Ordered with package extraction and resets: what they send from here on goes to the
    // new owner, and the whole model is queued again for it.
    std::lock_guard order(order_mutex_);
    std::lock_guard lock(uplink_mutex_);
    if (address == owner_ || delivered_ || done()) return false;
    owner_ = address;
    if (!uplink_) {
      // Not started yet: the first uplink goes to the new owner, as if it had been chosen.
      uplink_ = make_uplink(epoch_, std::move(channel));
      return true;
    }
    old = uplink_;
    epoch = ++epoch_;
    uplink_ = make_uplink(epoch, std::move(channel));
    // Whatever the new owner holds of the scene (an earlier stay of this capture, another
    // capture's model) goes first, so that it ends with exactly this session's model.
    uplink_->send_clear();
    if (camera) uplink_->send_camera(*camera);
    if (pipeline_ready_.load(std::memory_order_acquire)) pipeline_->queue_all_blocks();
    if (uplink_started_) uplink_->start();
    departures_.emplace_back([old, address] { old->leave(address, kLeaveTimeout); });
  }
  {
    // Packages not acknowledged by the old owner never will be: their blocks go out again.
    std::lock_guard timing(timing_mutex_);
    timings_.clear();
  }
  metrics_.migrations.Increment();
  stream_wake_.notify_all();
  spdlog::info("session {}: scene '{}' moves to {} (migration {})", params_.id, scene(), address, epoch);
  return true;
}

bool CaptureSession::build_pipeline() {
  try {
    pipeline_ = std::make_unique<fusion::FusionPipeline>(params_.fusion);
    return true;
  } catch (const Error& e) {
    if (params_.cuda_device && params_.cpu_fallback && e.code() == ErrorCode::kUnavailable) {
      spdlog::warn("session {}: no CUDA pipeline on GPU {} ({}); using the CPU backend", params_.id,
                   *params_.cuda_device, e.what());
      fusion::FusionOptions cpu = params_.fusion;
      cpu.backend = Backend::kCpu;
      pipeline_ = std::make_unique<fusion::FusionPipeline>(cpu);
      backend_ = "cpu";
      return true;
    }
    throw;
  }
}

void CaptureSession::fusion_loop() {
  std::function<void(const grpc::Status&)> ready;
  {
    std::lock_guard lock(mutex_);
    ready = std::move(ready_);
  }
  try {
    build_pipeline();
  } catch (...) {
    const grpc::Status status = rpc::to_status(std::current_exception());
    spdlog::error("session {}: cannot build the fusion pipeline: {}", params_.id, status.error_message());
    ready(status);
    finish_session(false, status.error_message());
    return;
  }
  std::shared_ptr<IngestUplink> first;
  {
    std::lock_guard lock(uplink_mutex_);
    pipeline_ready_.store(true, std::memory_order_release);
    uplink_started_ = true;
    first = uplink_;
    first->start();
  }
  // A failure of an uplink that has left already (the scene moved meanwhile) does not count.
  if (first->wait_welcome(config_.welcome_timeout) == IngestUplink::WelcomeWait::kFailed && first == uplink()) {
    const grpc::Status status = *first->failure();
    ready(status);
    first->stop();
    finish_session(false, status.error_message());
    return;
  }
  stream_thread_ = std::thread([this] { stream_loop(); });
  ready(grpc::Status::OK);

  decode_thread_ = std::thread([this] { decode_loop(); });
  std::unique_lock lock(mutex_);
  while (true) {
    wake_.wait(lock, [&] { return stopping_ || !decoded_.empty() || !resets_.empty() || decoder_done_; });
    if (stopping_) break;
    if (!resets_.empty()) {
      v1::ResetRequest request = std::move(resets_.front());
      resets_.pop_front();
      lock.unlock();
      run_reset(request);
      lock.lock();
      continue;
    }
    if (!decoded_.empty()) {
      QueuedFrame queued = std::move(decoded_.front());
      decoded_.pop_front();
      lock.unlock();
      fuse(queued);
      lock.lock();
      spare_frames_.push_back(std::move(queued.decoded));
      continue;
    }
    if (decoder_done_) break;
  }
  const bool stopped = stopping_;
  lock.unlock();
  if (decode_thread_.joinable()) decode_thread_.join();
  if (!stopped) pipeline_->finish();
  {
    std::lock_guard stream_lock(stream_mutex_);
    fusion_finished_ = true;
  }
  stream_wake_.notify_all();
}

void CaptureSession::decode_loop() {
  // Decodes the next frame while the fusion thread fuses the one before (they overlap on the
  // CPU; on a GPU the decoding is most of a session's CPU work).
  FrameDecoder decoder(params_.camera);
  std::unique_lock lock(mutex_);
  while (true) {
    wake_.wait(lock, [&] { return stopping_ || !frames_.empty() || ending_; });
    if (stopping_) break;
    if (frames_.empty()) {
      if (ending_) break;
      continue;
    }
    QueuedFrame queued = std::move(frames_.front());
    frames_.pop_front();
    if (!spare_frames_.empty()) {
      queued.decoded = std::move(spare_frames_.back());
      spare_frames_.pop_back();
    }
    lock.unlock();
    bool ok = true;
    metrics_.stage_wait.Observe(seconds_between(queued.arrival, Clock::now()));
    try {
      Stopwatch decode;
      decoder.decode(queued.frame, queued.decoded);
      metrics_.stage_decode.Observe(decode.elapsed_seconds());
    } catch (const Error& e) {
      reject(queued, e);
      ok = false;
    }
    lock.lock();
    if (ok) {
      decoded_.push_back(std::move(queued));
    } else {
      spare_frames_.push_back(std::move(queued.decoded));
    }
    wake_.notify_all();
  }
  decoder_done_ = true;
  wake_.notify_all();
}

void CaptureSession::fuse(QueuedFrame& queued) {
  const uint64_t sequence = queued.frame.sequence();
  const dataset::Frame& frame = queued.decoded;
  v1::CaptureResponse response;

  std::optional<Pose> given;
  if (params_.hello.options().use_provided_poses() || first_frame_) given = frame.ground_truth;
  fusion::FrameResult result;
  try {
    result = pipeline_->process(frame, given);
  } catch (const Error& e) {
    reject(queued, e);
    return;
  } catch (const std::exception& e) {
    reject(queued, Error(ErrorCode::kInternal, std::string("fusion: ") + e.what()));
    return;
  }
  first_frame_ = false;
  const auto fused_at = Clock::now();
  const auto& t = result.timings;
  metrics_.stage_fuse.Observe(t.total_ms / 1e3);
  metrics_.stage_upload.Observe(t.upload_ms / 1e3);
  if (result.tracking == fusion::TrackingState::kTracked || result.tracking == fusion::TrackingState::kLost) {
    metrics_.stage_raycast.Observe(t.raycast_ms / 1e3);
    metrics_.stage_track.Observe(t.icp_ms / 1e3);
  }
  metrics_.stage_allocate.Observe(t.allocation_ms / 1e3);
  metrics_.stage_integrate.Observe(t.integration_ms / 1e3);
  metrics_.stage_swap.Observe(t.swap_out_ms / 1e3);
  if (result.integrated) {
    newest_fused_arrival_.store(queued.arrival.time_since_epoch().count());
    stream_wake_.notify_all();
  }

  const bool provided = params_.hello.options().use_provided_poses();
  const v1::TrackingState tracking = tracking_of(result.tracking, provided);
  v1::FrameResult outcome = v1::FRAME_RESULT_FUSED;
  std::string error;
  if (result.tracking == fusion::TrackingState::kLost) {
    outcome = v1::FRAME_RESULT_TRACKING_LOST;
  } else if (result.pool_exhausted) {
    outcome = v1::FRAME_RESULT_REJECTED;
    error = "the session's block pool is full (the frame sees more blocks than --pool-blocks)";
  }

  // The camera goes to the viewers; its colour image answers texture requests.
  v1::CameraUpdate camera;
  rpc::to_proto(result.pose, *camera.mutable_pose());
  rpc::to_proto(params_.camera.depth, *camera.mutable_intrinsics());
  camera.set_tracking(tracking);
  camera.set_timestamp(frame.timestamp);
  {
    // Kept before it is sent: a move in between gives the new owner this camera.
    std::lock_guard lock(mutex_);
    last_camera_ = camera;
  }
  uplink()->send_camera(camera);

  {
    std::lock_guard lock(mutex_);
    --in_flight_;
    tracking_ = tracking;
    last_pose_ = result.pose;
    last_pose_valid_ = true;
    if (outcome == v1::FRAME_RESULT_FUSED) {
      ++fused_;
      metrics_.frames_fused.Increment();
      if (frame_latencies_.size() < kMaxLatencySamples) {
        frame_latencies_.push_back(seconds_between(queued.arrival, fused_at));
      }
      if (queued.frame.has_color()) {
        v1::TextureImage texture;
        *texture.mutable_image() = std::move(*queued.frame.mutable_color());
        rpc::to_proto(params_.camera.color, *texture.mutable_intrinsics());
        rpc::to_proto(result.pose, *texture.mutable_pose());
        texture.set_timestamp(frame.timestamp);
        latest_texture_ = std::move(texture);
      }
    } else if (outcome == v1::FRAME_RESULT_TRACKING_LOST) {
      ++lost_;
      metrics_.tracking_lost.Increment();
    } else {
      ++rejected_;
      metrics_.frames_rejected.Increment();
    }
    response = frame_ack(sequence, outcome);
    auto* ack = response.mutable_ack();
    if (!error.empty()) {
      set_error(ack->mutable_error(), grpc::StatusCode::RESOURCE_EXHAUSTED, error, sequence);
    }
    if (outcome == v1::FRAME_RESULT_FUSED) ack->set_processing_seconds(seconds_between(queued.arrival, fused_at));
    ack->set_model_blocks(pipeline_->block_count());
    complete_slot_locked(queued.slot, std::move(response));
    flush_acks_locked();
  }
  deliver_outbox();
}

void CaptureSession::reject(const QueuedFrame& queued, const Error& error) {
  metrics_.frames_rejected.Increment();
  const uint64_t sequence = queued.frame.sequence();
  {
    std::lock_guard lock(mutex_);
    ++rejected_;
    --in_flight_;
    v1::CaptureResponse response = frame_ack(sequence, v1::FRAME_RESULT_REJECTED);
    set_error(response.mutable_ack()->mutable_error(), rpc::to_grpc_code(error.code()), error.what(), sequence);
    complete_slot_locked(queued.slot, std::move(response));
    flush_acks_locked();
  }
  deliver_outbox();
}

v1::CaptureResponse CaptureSession::frame_ack(uint64_t sequence, v1::FrameResult result) const {
  v1::CaptureResponse response;
  auto* ack = response.mutable_ack();
  ack->set_sequence(sequence);
  ack->set_result(result);
  ack->set_tracking(tracking_);
  if (last_pose_valid_) rpc::to_proto(last_pose_, *ack->mutable_pose());
  ack->set_frames_received(received_);
  ack->set_frames_fused(fused_);
  ack->set_frames_dropped(dropped_);
  return response;
}

uint64_t CaptureSession::reserve_slot_locked() {
  const uint64_t id = next_slot_++;
  AckSlot slot;
  slot.id = id;
  acks_.push_back(std::move(slot));
  return id;
}

void CaptureSession::complete_slot_locked(uint64_t slot, v1::CaptureResponse&& response) {
  for (AckSlot& s : acks_) {
    if (s.id == slot) {
      s.ready = true;
      s.response = std::move(response);
      return;
    }
  }
}

void CaptureSession::flush_acks_locked() {
  while (!acks_.empty() && acks_.front().ready) {
    outbox_.push_back(std::move(acks_.front().response));
    acks_.pop_front();
  }
}

void CaptureSession::deliver_outbox() {
  std::lock_guard delivering(delivery_mutex_);
  std::deque<v1::CaptureResponse> batch;
  std::shared_ptr<CaptureStream> stream;
  {
    std::lock_guard lock(mutex_);
    batch.swap(outbox_);
    stream = call_;
  }
  if (!stream) return;
  for (auto& response : batch) stream->deliver(std::move(response));
}

void CaptureSession::post(v1::CaptureResponse&& response) {
  {
    std::lock_guard lock(mutex_);
    outbox_.push_back(std::move(response));
  }
  deliver_outbox();
}

std::shared_ptr<CaptureStream> CaptureSession::call() const {
  std::lock_guard lock(mutex_);
  return call_;
}

void CaptureSession::submit(v1::RgbdFrame&& frame, Clock::time_point arrival) {
  metrics_.frames_received.Increment();
  {
    std::lock_guard lock(mutex_);
    ++received_;
    const uint64_t sequence = frame.sequence();
    std::string problem;
    if (ending_) {
      problem = "frame after EndOfCapture";
    } else if (any_sequence_ && sequence <= last_sequence_) {
      problem = "sequence " + std::to_string(sequence) + " does not increase (last " + std::to_string(last_sequence_) + ")";
    } else if (params_.hello.options().use_provided_poses() && !frame.has_pose()) {
      problem = "frame without pose, but the session uses provided poses";
    } else if (!frame.has_depth()) {
      problem = "frame without depth image";
    }
    if (problem.empty()) {
      any_sequence_ = true;
      last_sequence_ = sequence;
    }
    if (!problem.empty()) {
      ++rejected_;
      metrics_.frames_rejected.Increment();
      const uint64_t slot = reserve_slot_locked();
      v1::CaptureResponse response = frame_ack(sequence, v1::FRAME_RESULT_REJECTED);
      set_error(response.mutable_ack()->mutable_error(), grpc::StatusCode::INVALID_ARGUMENT, problem, sequence);
      complete_slot_locked(slot, std::move(response));
    } else if (in_flight_ >= config_.frame_queue + 1) {
      // Fusion is busy and the queue is full: drop, never wait.
      ++dropped_;
      metrics_.frames_dropped.Increment();
      const uint64_t slot = reserve_slot_locked();
      complete_slot_locked(slot, frame_ack(sequence, v1::FRAME_RESULT_DROPPED));
    } else {
      ++in_flight_;
      QueuedFrame queued;
      queued.frame = std::move(frame);
      queued.arrival = arrival;
      queued.slot = reserve_slot_locked();
      frames_.push_back(std::move(queued));
      wake_.notify_all();
    }
    flush_acks_locked();
  }
  deliver_outbox();
}

void CaptureSession::texture_answer(v1::TextureImage&& image) { uplink()->send_texture(image); }

void CaptureSession::end_of_capture(uint64_t last_sequence) {
  std::lock_guard lock(mutex_);
  if (last_sequence != 0 && any_sequence_ && last_sequence != last_sequence_) {
    spdlog::warn("session {}: EndOfCapture says the last frame was {}, the service saw {}", params_.id, last_sequence,
                 last_sequence_);
  }
  ending_ = true;
  completion_wanted_ = true;
  wake_.notify_all();
}

void CaptureSession::detach() {
  std::shared_ptr<CaptureStream> gone;
  {
    std::lock_guard lock(mutex_);
    gone = std::move(call_);
    ending_ = true;
    wake_.notify_all();
  }
}

void CaptureSession::on_texture_request(const v1::TextureRequest& request) {
  if (params_.hello.options().answers_texture_requests()) {
    v1::CaptureResponse response;
    *response.mutable_texture_request() = request;
    post(std::move(response));
    return;
  }
  std::optional<v1::TextureImage> image;
  {
    std::lock_guard lock(mutex_);
    image = latest_texture_;
  }
  // Without a fused colour frame there is nothing to answer; the request expires at the server.
  if (!image) return;
  image->set_request_id(request.request_id());
  uplink()->send_texture(*image);
}

void CaptureSession::on_reset_request(const v1::ResetRequest& request) {
  std::lock_guard lock(mutex_);
  resets_.push_back(request);
  wake_.notify_all();
}

void CaptureSession::run_reset(const v1::ResetRequest& request) {
  std::optional<BlockRegion> region;
  try {
    region.emplace(request.region(), params_.fusion.voxel_size);
  } catch (const Error& e) {
    // The model server checks regions before it forwards them; answer an unusable one with an
    // empty removal so that the viewer's reset ends (with 0 blocks) instead of timing out.
    spdlog::warn("session {}: reset {} has a bad region, nothing removed: {}", params_.id, request.reset_id(), e.what());
  }
  size_t removed = 0;
  {
    // Ordered with package extraction: a package taken before the reset goes out before the
    // removal, one taken after it cannot hold the deleted blocks.
    std::lock_guard order(order_mutex_);
    std::vector<BlockKey> keys;
    if (region && region->everything()) {
      keys = pipeline_->reset_visible();
    } else if (region) {
      keys = pipeline_->reset_visible([&](BlockKey key) { return region->contains(key); });
    }
    removed = keys.size();
    uplink()->send_removal(request.reset_id(), keys);
  }
  spdlog::info("session {}: reset {} by '{}' removed {} blocks", params_.id, request.reset_id(),
               request.requested_by(), removed);
  v1::CaptureResponse response;
  auto* notice = response.mutable_reset();
  notice->set_reset_id(request.reset_id());
  *notice->mutable_region() = request.region();
  notice->set_removed_blocks(static_cast<uint32_t>(removed));
  notice->set_requested_by(request.requested_by());
  post(std::move(response));
}

std::optional<std::string> CaptureSession::stop_reason() const {
  std::lock_guard lock(mutex_);
  if (!failure_.empty()) return failure_;
  if (stopping_) return std::string("the service stopped before the model server had every block");
  return std::nullopt;
}

bool CaptureSession::send_package() {
  fusion::Package package;
  v1::BlockBatch batch;
  {
    std::lock_guard order(order_mutex_);
    const auto newest = Clock::time_point(Clock::duration(newest_fused_arrival_.load()));
    if (pipeline_->extract_package(config_.package_blocks, package) == 0) return false;
    Stopwatch encode;
    codec::EncodeOptions options;
    options.zstd_level = config_.zstd_level;
    options.layout = codec::BatchLayout::kWholeBatch;
    std::vector<uint8_t> bytes = codec::encode_tsdf_batch(config_.codec, package.keys, package.blocks, options);
    metrics_.stage_encode.Observe(encode.elapsed_seconds());
    batch.set_codec(proto_codec(config_.codec));
    batch.set_block_count(static_cast<uint32_t>(package.size()));
    batch.set_payload(reinterpret_cast<const char*>(bytes.data()), bytes.size());
    const uint64_t payload = bytes.size();
    const uint64_t sequence = uplink()->send_blocks(std::move(batch));
    {
      std::lock_guard timing(timing_mutex_);
      timings_.push_back(PackageTiming{sequence, newest});
      ++packages_;
      blocks_sent_ += package.size();
      payload_bytes_ += payload;
    }
  }
  metrics_.sent_blocks.Increment(static_cast<double>(package.size()));
  return true;
}

void CaptureSession::on_acknowledged(uint64_t epoch, uint64_t durable) {
  const auto now = Clock::now();
  // The timings are those of the current uplink's packages (epoch() before timing_mutex_, as
  // in move_to).
  if (epoch != this->epoch()) return;
  std::lock_guard lock(timing_mutex_);
  while (!timings_.empty() && timings_.front().sequence <= durable) {
    const double latency = seconds_between(timings_.front().newest_arrival, now);
    if (timings_.front().newest_arrival.time_since_epoch().count() != 0) {
      metrics_.ack_latency.Observe(latency);
      if (ack_latencies_.size() < kMaxLatencySamples) ack_latencies_.push_back(latency);
    }
    timings_.pop_front();
  }
}

void CaptureSession::stream_loop() {
  const auto period = config_.package_rate > 0
                          ? std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / config_.package_rate))
                          : Clock::duration::zero();
  auto next = Clock::now();
  while (true) {
    bool finished = false;
    {
      std::unique_lock lock(stream_mutex_);
      if (!fusion_finished_) {
        // Live: at the package rate, and only when there is something to send.
        stream_wake_.wait_until(lock, next, [&] { return fusion_finished_; });
      }
      finished = fusion_finished_;
    }
    if (const auto reason = stop_reason()) {
      finish_session(false, *reason);
      return;
    }
    const std::shared_ptr<IngestUplink> up = uplink();
    if (!up->has_room()) {
      up->wait_for_room(kRoomPoll);
      continue;
    }
    const bool sent = send_package();
    if (!finished) {
      next = std::max(next + period, Clock::now() - period);
      if (!sent) next = Clock::now() + std::max<Clock::duration>(period, std::chrono::milliseconds(5));
      continue;
    }
    if (sent) continue;
    // Everything fused is in the uplink: mark the end and wait until the model server has it
    // all. A move meanwhile queued the whole model for the new owner: flush it there and end
    // there instead.
    const uint64_t end = up->send_end();
    bool moved = false;
    while (!up->wait_durable(end, kDurablePoll)) {
      if (const auto reason = stop_reason()) {
        finish_session(false, *reason);
        return;
      }
      if (uplink() != up) {
        moved = true;
        break;
      }
    }
    if (moved) continue;
    // The model server ends the Ingest call once it has everything; then the scene is free for
    // the next capture.
    up->wait_closed(kCloseTimeout);
    {
      std::lock_guard lock(uplink_mutex_);
      if (uplink_ != up) continue;
      delivered_ = true;  // no more moves: the owner has the whole model
    }
    break;
  }
  std::shared_ptr<CaptureStream> stream;
  bool wanted = false;
  v1::CaptureResponse response;
  {
    std::lock_guard lock(mutex_);
    wanted = completion_wanted_;
    stream = call_;
    auto* complete = response.mutable_complete();
    complete->set_frames_received(received_);
    complete->set_frames_fused(fused_);
    complete->set_frames_dropped(dropped_);
    std::lock_guard timing(timing_mutex_);
    complete->set_blocks_sent(blocks_sent_);
    complete->set_bytes_sent(payload_bytes_);
  }
  uplink()->stop();
  // Done before the client hears of it: a capture of the same scene may follow at once.
  finish_session(true, "");
  if (stream && wanted) {
    // After every acknowledgement: the client stops reading at CaptureComplete.
    post(std::move(response));
    stream->finish(grpc::Status::OK);
  }
}

void CaptureSession::on_uplink_failed(const grpc::Status& status) {
  std::shared_ptr<CaptureStream> stream;
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    failure_ = "model server: " + status.error_message();
    stream = call_;
    wake_.notify_all();
  }
  stream_wake_.notify_all();
  // The streamer reports the end of the session (or the fusion thread, before it started).
  if (stream) stream->finish(grpc::Status(status.error_code(), "model server: " + status.error_message()));
}

void CaptureSession::finish_session(bool complete, const std::string& error) {
  if (reported_.exchange(true)) return;
  if (config_.on_session_done) {
    SessionReport report;
    report.session_id = params_.id;
    report.scene_id = params_.hello.scene_id();
    report.backend = backend_;
    report.complete = complete;
    report.error = error;
    {
      std::lock_guard lock(mutex_);
      report.frames_received = received_;
      report.frames_fused = fused_;
      report.frames_dropped = dropped_;
      report.frames_rejected = rejected_;
      report.tracking_lost = lost_;
      report.frame_latencies = frame_latencies_;
    }
    {
      std::lock_guard lock(timing_mutex_);
      report.packages_sent = packages_;
      report.blocks_sent = blocks_sent_;
      report.payload_bytes_sent = payload_bytes_;
      report.ack_latencies = ack_latencies_;
    }
    report.reconnects = reconnects_.load();
    if (pipeline_) {
      report.model_blocks = pipeline_->block_count();
      if (config_.report_blocks) report.blocks = pipeline_->blocks();
    }
    config_.on_session_done(report);
  }
  {
    std::lock_guard lock(done_mutex_);
    done_.store(true);
  }
  done_cv_.notify_all();
}

void CaptureSession::stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    wake_.notify_all();
  }
  stream_wake_.notify_all();
  if (const auto up = uplink()) up->stop();
}

bool CaptureSession::wait_done(std::chrono::milliseconds timeout) {
  std::unique_lock lock(done_mutex_);
  return done_cv_.wait_for(lock, timeout, [&] { return done_.load(); });
}

size_t CaptureSession::stream_set_size() const {
  return pipeline_ready_.load(std::memory_order_acquire) && !done_.load() ? pipeline_->stream_set_size() : 0;
}

uint64_t CaptureSession::unacked_bytes() const {
  const auto up = uplink();
  return up ? up->unacked_bytes() : 0;
}

}  // namespace slamcast::reconstruction
