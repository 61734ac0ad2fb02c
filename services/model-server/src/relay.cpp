#include "relay.h"

#include <spdlog/spdlog.h>

#include "slamcast/model_server/scene.h"
#include "slamcast/rpc/status.h"
#include "streams.h"

namespace slamcast::model_server {
namespace {

v1::ExploreResponse explore_error(ErrorCode code, const std::string& text, uint64_t request_id) {
  v1::ExploreResponse response;
  auto* error = response.mutable_error();
  error->set_code(static_cast<int32_t>(rpc::to_grpc_code(code)));
  error->set_message(text);
  error->set_request_id(request_id);
  return response;
}

}  // namespace

SceneRelay::SceneRelay(Scene& scene) : scene_(scene) {}

// ---- Capture source ----------------------------------------------------------------------------

std::shared_ptr<IngestStream> SceneRelay::claim_source(const std::shared_ptr<IngestStream>& stream,
                                                       const std::string& source_id, const std::string& device_name,
                                                       uint64_t camera_peer_id, bool handoff) {
  std::lock_guard lock(mutex_);
  auto current = source_.lock();
  if (current && current->closed()) current.reset();
  if (current && source_id_ != source_id) {
    if (handoff || source_handoff_) {
      throw Error(ErrorCode::kUnavailable, "scene '" + scene_.id() + "' is busy: " +
                                               (source_handoff_ ? "a handoff" : "a capture") +
                                               " streams into it; retry later");
    }
    throw Error(ErrorCode::kAlreadyExists,
                "scene '" + scene_.id() + "' already has a capture source streaming into it ('" + source_id_ + "')");
  }
  const bool same_capture = source_id_ == source_id && camera_.peer_id() != 0;
  source_ = stream;
  source_ptr_ = stream.get();
  source_id_ = source_id;
  source_handoff_ = handoff;
  if (!same_capture) {
    camera_.Clear();
    camera_.set_peer_id(camera_peer_id);
    camera_known_ = false;
    camera_ever_known_ = false;
  }
  camera_.set_kind(v1::PEER_KIND_CAPTURE_CAMERA);
  camera_.set_name(device_name);
  if (away_ == kSceneMoved && !handoff) away_ = nullptr;  // the capture (came) back here
  ++peers_version_;
  return current;
}

size_t SceneRelay::end_viewers(const char* why, bool refuse) {
  std::vector<std::shared_ptr<ExploreStream>> viewers;
  std::map<uint64_t, Waiting> textures, resets;
  {
    std::lock_guard lock(mutex_);
    if (refuse) {
      away_ = why;
      away_since_ = Clock::now();
    }
    for (const auto& [id, viewer] : viewers_) {
      if (auto stream = viewer.stream.lock()) viewers.push_back(std::move(stream));
    }
    textures.swap(textures_);
    resets.swap(resets_);
  }
  fail_waiting(textures, why);
  fail_waiting(resets, why);
  for (const auto& viewer : viewers) viewer->finish(grpc::Status(grpc::StatusCode::UNAVAILABLE, why));
  return viewers.size();
}

void SceneRelay::end_viewers(const char* why) { end_viewers(why, false); }
void SceneRelay::send_viewers_away(const char* why) { end_viewers(why, true); }

void SceneRelay::welcome_viewers(const char* why) {
  std::lock_guard lock(mutex_);
  if (away_ == why) away_ = nullptr;
}

const char* SceneRelay::away() const {
  std::lock_guard lock(mutex_);
  return away_;
}

std::optional<Clock::time_point> SceneRelay::moved_since() const {
  std::lock_guard lock(mutex_);
  if (away_ != kSceneMoved) return std::nullopt;
  return away_since_;
}

std::string SceneRelay::device_name() const {
  std::lock_guard lock(mutex_);
  return camera_.name();
}

std::optional<v1::CameraUpdate> SceneRelay::last_camera() const {
  std::lock_guard lock(mutex_);
  if (!camera_ever_known_) return std::nullopt;
  v1::CameraUpdate camera;
  *camera.mutable_pose() = camera_.pose();
  if (camera_.has_intrinsics()) *camera.mutable_intrinsics() = camera_.intrinsics();
  camera.set_tracking(camera_.tracking());
  camera.set_timestamp(camera_.timestamp());
  return camera;
}

CaptureInfo SceneRelay::capture_info() const {
  CaptureInfo capture;
  capture.device_name = device_name();
  if (const auto camera = last_camera()) capture.camera = camera->SerializeAsString();
  return capture;
}

void SceneRelay::restore_capture(const CaptureInfo& capture, uint64_t camera_peer_id) {
  v1::CameraUpdate camera;
  const bool parsed = !capture.camera.empty() && camera.ParseFromString(capture.camera);
  if (!capture.camera.empty() && !parsed) {
    spdlog::warn("scene {}: the stored capture camera does not parse; the scene is served without it", scene_.id());
  }
  std::lock_guard lock(mutex_);
  camera_.Clear();
  camera_.set_peer_id(camera_peer_id);
  camera_.set_kind(v1::PEER_KIND_CAPTURE_CAMERA);
  camera_.set_name(capture.device_name);
  camera_known_ = false;
  camera_ever_known_ = parsed;
  if (parsed) {
    *camera_.mutable_pose() = camera.pose();
    if (camera.has_intrinsics()) *camera_.mutable_intrinsics() = camera.intrinsics();
    camera_.set_tracking(camera.tracking());
    camera_.set_timestamp(camera.timestamp());
  }
  ++peers_version_;
}

std::optional<size_t> SceneRelay::scene_moved(const IngestStream* stream) {
  {
    std::lock_guard lock(mutex_);
    if (source_ptr_ != stream) return std::nullopt;
  }
  return end_viewers(kSceneMoved, true);
}

void SceneRelay::release_source(const IngestStream* stream) {
  std::map<uint64_t, Waiting> textures, resets;
  {
    std::lock_guard lock(mutex_);
    if (source_ptr_ != stream) return;
    source_.reset();
    source_ptr_ = nullptr;
    camera_known_ = false;
    ++peers_version_;
    textures.swap(textures_);
    resets.swap(resets_);
  }
  fail_waiting(textures, "the capture ended before it answered");
  fail_waiting(resets, "the capture ended before it answered");
}

void SceneRelay::fail_waiting(std::map<uint64_t, Waiting>& waiting, const std::string& why) {
  for (auto& [id, w] : waiting) {
    if (auto viewer = w.viewer.lock()) {
      viewer->deliver(explore_error(ErrorCode::kFailedPrecondition, why, w.viewer_request_id));
    }
  }
}

std::shared_ptr<IngestStream> SceneRelay::source() const {
  std::lock_guard lock(mutex_);
  return source_.lock();
}

bool SceneRelay::capture_active() const {
  std::lock_guard lock(mutex_);
  const auto source = source_.lock();
  return source && !source->closed();
}

void SceneRelay::update_camera(const v1::CameraUpdate& camera) {
  std::lock_guard lock(mutex_);
  *camera_.mutable_pose() = camera.pose();
  if (camera.has_intrinsics()) *camera_.mutable_intrinsics() = camera.intrinsics();
  camera_.set_tracking(camera.tracking());
  camera_.set_timestamp(camera.timestamp());
  camera_known_ = true;
  camera_ever_known_ = true;
  ++peers_version_;
}

// ---- Viewers -----------------------------------------------------------------------------------

const char* SceneRelay::viewer_joined(uint64_t peer_id, const std::string& name,
                                      const std::shared_ptr<ExploreStream>& stream) {
  std::lock_guard lock(mutex_);
  if (away_ != nullptr) return away_;
  Viewer& viewer = viewers_[peer_id];
  viewer.stream = stream;
  viewer.ptr = stream.get();
  viewer.sent_version = 0;
  viewer.peer.Clear();
  viewer.peer.set_peer_id(peer_id);
  viewer.peer.set_kind(v1::PEER_KIND_VIEWER);
  viewer.peer.set_name(name);
  ++peers_version_;
  if (scene_.metrics().active_sessions) scene_.metrics().active_sessions->Set(static_cast<double>(viewers_.size()));
  return nullptr;
}

void SceneRelay::viewer_left(uint64_t peer_id, const ExploreStream* stream) {
  std::lock_guard lock(mutex_);
  const auto it = viewers_.find(peer_id);
  if (it == viewers_.end() || it->second.ptr != stream) return;  // resumed by a newer call
  viewers_.erase(it);
  ++peers_version_;
  if (scene_.metrics().active_sessions) scene_.metrics().active_sessions->Set(static_cast<double>(viewers_.size()));
}

void SceneRelay::viewer_pose(uint64_t peer_id, const v1::ViewerPose& pose) {
  std::lock_guard lock(mutex_);
  const auto it = viewers_.find(peer_id);
  if (it == viewers_.end()) return;
  *it->second.peer.mutable_pose() = pose.pose();
  if (pose.has_intrinsics()) *it->second.peer.mutable_intrinsics() = pose.intrinsics();
  it->second.peer.set_timestamp(pose.timestamp());
  ++peers_version_;
}

size_t SceneRelay::viewers() const {
  std::lock_guard lock(mutex_);
  return viewers_.size();
}

void SceneRelay::broadcast_peers() {
  struct Target {
    std::shared_ptr<ExploreStream> stream;
    uint64_t peer_id;
  };
  std::vector<Target> targets;
  std::vector<v1::Peer> peers;
  uint64_t version = 0;
  {
    std::lock_guard lock(mutex_);
    version = peers_version_;
    for (auto& [id, viewer] : viewers_) {
      if (viewer.sent_version == version) continue;
      if (auto stream = viewer.stream.lock()) targets.push_back({std::move(stream), id});
    }
    if (targets.empty()) return;
    // The live camera, or where the capture that made the model ended (a viewer may look from
    // there); a handoff streaming in is no capture.
    if (camera_ever_known_) {
      peers.push_back(camera_);
      peers.back().set_live(camera_known_ && source_ptr_ != nullptr && !source_handoff_);
    }
    for (const auto& [id, viewer] : viewers_) peers.push_back(viewer.peer);
  }
  // Latest wins: a viewer whose queue is full gets the table on a later tick.
  std::vector<std::pair<uint64_t, const ExploreStream*>> sent;
  for (const Target& target : targets) {
    v1::ExploreResponse response;
    auto* list = response.mutable_peers();
    for (const v1::Peer& peer : peers) {
      if (peer.kind() == v1::PEER_KIND_VIEWER && peer.peer_id() == target.peer_id) continue;
      *list->add_peers() = peer;
    }
    if (target.stream->offer(std::move(response))) sent.emplace_back(target.peer_id, target.stream.get());
  }
  std::lock_guard lock(mutex_);
  for (const auto& [id, ptr] : sent) {
    const auto it = viewers_.find(id);
    if (it != viewers_.end() && it->second.ptr == ptr) it->second.sent_version = version;
  }
}

// ---- Textures and resets -----------------------------------------------------------------------

void SceneRelay::request_texture(const std::shared_ptr<ExploreStream>& viewer, const std::string& viewer_name,
                                 uint64_t request_id) {
  std::shared_ptr<IngestStream> source;
  uint64_t id = 0;
  {
    std::lock_guard lock(mutex_);
    source = source_.lock();
    if (source && !source->closed()) {
      id = next_request_id_++;
      textures_[id] = Waiting{viewer, request_id, Clock::now()};
    }
  }
  if (id == 0) {
    viewer->deliver(explore_error(ErrorCode::kFailedPrecondition, "no capture is running in this scene", request_id));
    return;
  }
  v1::IngestResponse forward;
  forward.mutable_texture_request()->set_request_id(id);
  forward.mutable_texture_request()->set_requester_name(viewer_name);
  source->deliver(std::move(forward));
}

bool SceneRelay::deliver_texture(v1::TextureImage& image) {
  std::vector<std::shared_ptr<ExploreStream>> targets;
  {
    std::lock_guard lock(mutex_);
    if (image.request_id() == 0) {
      for (const auto& [id, viewer] : viewers_) {
        if (auto stream = viewer.stream.lock()) targets.push_back(std::move(stream));
      }
    } else {
      const auto it = textures_.find(image.request_id());
      if (it == textures_.end()) return false;
      if (auto stream = it->second.viewer.lock()) targets.push_back(std::move(stream));
      image.set_request_id(it->second.viewer_request_id);
      textures_.erase(it);
    }
  }
  for (const auto& stream : targets) {
    v1::ExploreResponse response;
    *response.mutable_texture() = image;
    stream->deliver(std::move(response));
  }
  return true;
}

void SceneRelay::request_reset(const std::shared_ptr<ExploreStream>& viewer, const std::string& viewer_name,
                               const v1::ResetRegion& reset) {
  std::shared_ptr<IngestStream> source;
  uint64_t id = 0;
  {
    std::lock_guard lock(mutex_);
    source = source_.lock();
    if (source && !source->closed()) {
      id = next_request_id_++;
      resets_[id] = Waiting{viewer, reset.request_id(), Clock::now()};
    }
  }
  if (id == 0) {
    viewer->deliver(
        explore_error(ErrorCode::kFailedPrecondition, "no capture is running in this scene", reset.request_id()));
    return;
  }
  v1::IngestResponse forward;
  auto* request = forward.mutable_reset_request();
  request->set_reset_id(id);
  *request->mutable_region() = reset.region();
  request->set_requested_by(viewer_name);
  source->deliver(std::move(forward));
}

void SceneRelay::reset_done(uint64_t reset_id, uint32_t removed_blocks) {
  Waiting waiting;
  {
    std::lock_guard lock(mutex_);
    const auto it = resets_.find(reset_id);
    if (it == resets_.end()) return;  // expired, or its viewer is gone
    waiting = it->second;
    resets_.erase(it);
  }
  if (auto viewer = waiting.viewer.lock()) {
    v1::ExploreResponse response;
    response.mutable_reset_done()->set_request_id(waiting.viewer_request_id);
    response.mutable_reset_done()->set_removed_blocks(removed_blocks);
    viewer->deliver(std::move(response));
  }
}

void SceneRelay::expire_requests(Clock::time_point now, Clock::duration max_age) {
  std::map<uint64_t, Waiting> expired;
  {
    std::lock_guard lock(mutex_);
    for (auto* table : {&textures_, &resets_}) {
      for (auto it = table->begin(); it != table->end();) {
        if (now - it->second.since > max_age) {
          expired.emplace(it->first, it->second);
          it = table->erase(it);
        } else {
          ++it;
        }
      }
    }
  }
  for (auto& [id, w] : expired) {
    if (auto viewer = w.viewer.lock()) {
      viewer->deliver(explore_error(ErrorCode::kUnavailable, "the capture did not answer in time", w.viewer_request_id));
    }
  }
}

}  // namespace slamcast::model_server
