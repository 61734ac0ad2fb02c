#pragma once
// The live side of a scene: its capture source (the Ingest call streaming into it), the viewers
// connected now, and what travels between them: poses (the capture camera and the viewers, as
// PeerPoses), texture requests and images, reset requests and their completion.
//
// Locking: the relay's mutex guards its tables only; messages are sent after it is released
// (a send may run stream reactions on the calling thread).

#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "slamcast/model_server/session.h"
#include "slamcast/model_server/storage.h"
#include "slamcast/v1/explore.pb.h"
#include "slamcast/v1/ingest.pb.h"

namespace slamcast::model_server {

class Scene;
class ExploreStream;
class IngestStream;

// The texts of the UNAVAILABLE statuses a scene's Explore calls end with: its capture or its
// stored copy moved to another model server; a handoff brings it here and is not finished;
// a capture re-created it at another voxel size.
inline constexpr const char* kSceneMoved = "scene moved to another model server; reconnect through the gateway";
inline constexpr const char* kSceneArriving =
    "scene is arriving from another model server; retry in a moment";
inline constexpr const char* kSceneRecreated = "scene was re-created at another voxel size; reconnect";

class SceneRelay {
 public:
  explicit SceneRelay(Scene& scene);

  // ---- Capture source ----
  // Makes `stream` the scene's source. The same source id replaces a previous call (returned,
  // for the caller to end with ABORTED); another source id while one streams is
  // Error(kAlreadyExists), or Error(kUnavailable) when either of them is a handoff.
  std::shared_ptr<IngestStream> claim_source(const std::shared_ptr<IngestStream>& stream, const std::string& source_id,
                                             const std::string& device_name, uint64_t camera_peer_id,
                                             bool handoff = false);
  // The call ended; waiting viewers are told no capture is running.
  void release_source(const IngestStream* stream);
  // The capture moved to another model server (SceneMoved from the source `stream`): every
  // viewer's call ends with UNAVAILABLE kSceneMoved, and so do new ones until a source claims
  // the scene again. Returns how many viewers were connected; nullopt (nothing changes) when
  // `stream` is not the scene's source.
  std::optional<size_t> scene_moved(const IngestStream* stream);
  std::shared_ptr<IngestStream> source() const;
  // An Ingest call (capture or handoff) streams into the scene.
  bool capture_active() const;
  void update_camera(const v1::CameraUpdate& camera);
  // The capture device's name and camera as last known (a handoff takes them along).
  std::string device_name() const;
  std::optional<v1::CameraUpdate> last_camera() const;
  // The same for the scene's data, and restored from it (recovery): the camera, with
  // `camera_peer_id`, is shown to viewers as the ended capture's (Peer.live false).
  CaptureInfo capture_info() const;
  void restore_capture(const CaptureInfo& capture, uint64_t camera_peer_id);

  // ---- Viewers ----
  // Ends every viewer's call (and the texture and reset requests they wait for) with
  // UNAVAILABLE `why`; send_viewers_away also refuses new ones with it until
  // welcome_viewers(why) (which does nothing while they are away for another reason).
  void end_viewers(const char* why);
  void send_viewers_away(const char* why);
  void welcome_viewers(const char* why);
  // Why viewers are refused now; nullptr while they are welcome.
  const char* away() const;
  // When the capture moved away (SceneMoved), while viewers are away for that.
  std::optional<Clock::time_point> moved_since() const;
  // nullptr when the viewer joined, else why it may not (nothing joined).
  const char* viewer_joined(uint64_t peer_id, const std::string& name, const std::shared_ptr<ExploreStream>& stream);
  void viewer_left(uint64_t peer_id, const ExploreStream* stream);
  void viewer_pose(uint64_t peer_id, const v1::ViewerPose& pose);
  size_t viewers() const;
  // Sends PeerPoses to every viewer that has not seen the latest peer table (ticker).
  void broadcast_peers();

  // ---- Textures and resets ----
  // Forwards a viewer's texture request to the source, or answers FAILED_PRECONDITION.
  void request_texture(const std::shared_ptr<ExploreStream>& viewer, const std::string& viewer_name,
                       uint64_t request_id);
  // An image from the source: to the viewer that asked, or to every viewer (request id 0).
  // False when the request id is unknown (nobody waits for it).
  bool deliver_texture(v1::TextureImage& image);
  void request_reset(const std::shared_ptr<ExploreStream>& viewer, const std::string& viewer_name,
                     const v1::ResetRegion& reset);
  // The source executed reset `reset_id` (its BlockRemoval is applied).
  void reset_done(uint64_t reset_id, uint32_t removed_blocks);
  // Forgets texture and reset requests older than `max_age`, telling their viewers.
  void expire_requests(Clock::time_point now, Clock::duration max_age);

 private:
  struct Viewer {
    std::weak_ptr<ExploreStream> stream;
    const ExploreStream* ptr = nullptr;
    v1::Peer peer;
    uint64_t sent_version = 0;
  };
  struct Waiting {
    std::weak_ptr<ExploreStream> viewer;
    uint64_t viewer_request_id = 0;
    Clock::time_point since;
  };

  void fail_waiting(std::map<uint64_t, Waiting>& waiting, const std::string& why);
  // Ends the viewers' calls; with `refuse`, later ones are refused with `why` too.
  size_t end_viewers(const char* why, bool refuse);

  Scene& scene_;
  mutable std::mutex mutex_;
  std::weak_ptr<IngestStream> source_;
  const IngestStream* source_ptr_ = nullptr;
  std::string source_id_;
  bool source_handoff_ = false;
  v1::Peer camera_;
  bool camera_known_ = false;
  bool camera_ever_known_ = false;
  const char* away_ = nullptr;
  Clock::time_point away_since_;
  std::map<uint64_t, Viewer> viewers_;
  uint64_t peers_version_ = 1;
  uint64_t next_request_id_ = 1;
  std::map<uint64_t, Waiting> textures_;
  std::map<uint64_t, Waiting> resets_;
};

}  // namespace slamcast::model_server
