#pragma once
// Where a scene this server does not hold is (ingest.proto, step 8), for the viewers that ask
// for it here: the handoffs other model servers announced to this one (AnnounceHandoffs), and
// the answers of the other servers of the ring to FindScene. A viewer gets UNAVAILABLE (retry)
// while the scene is on its way here or held elsewhere, NOT_FOUND when nobody that answered
// holds it. Lookups of one scene share one round of calls (at most kDeadline long); answers
// are kept for kCacheTtl. Thread-safe.

#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "slamcast/model_server/metrics.h"
#include "slamcast/model_server/session.h"
#include "slamcast/rpc/routing.h"
#include "slamcast/v1/ingest.grpc.pb.h"

namespace slamcast::model_server {

class PeerRing;

// The text of the UNAVAILABLE status for a scene another server holds (ingest.proto, step 8).
inline constexpr const char* kSceneHeldElsewhere =
    "scene is held by another model server and moves to its owner; retry in a moment";

class SceneLocator {
 public:
  // Each FindScene call's deadline, and how long answers are kept.
  static constexpr auto kDeadline = std::chrono::milliseconds(500);
  static constexpr auto kCacheTtl = std::chrono::seconds(1);
  // Scenes looked up at once; beyond, viewers are told to retry.
  static constexpr size_t kMaxLookups = 256;
  // Announcements kept; AnnounceHandoffs beyond is RESOURCE_EXHAUSTED.
  static constexpr size_t kMaxAnnounced = 100000;
  static constexpr size_t kMaxAnnouncedPerCall = 10000;

  using Done = std::function<void(const grpc::Status&)>;

  SceneLocator(const PeerRing& peers, rpc::ChannelPool& channels, ServerMetrics& metrics);
  ~SceneLocator();
  SceneLocator(const SceneLocator&) = delete;
  SceneLocator& operator=(const SceneLocator&) = delete;

  // The status for a viewer of `scene`, which this server does not hold: `done` runs at once
  // (an announcement, a kept answer) or on a gRPC thread once the peers answered or the
  // deadline passed; never with a lock of the locator held.
  void locate(const std::string& scene, Done done);
  // AnnounceHandoffs, validated as a whole (Error(kInvalidArgument), nothing taken) and
  // taken; Error(kResourceExhausted) when too many are kept. Returns how many were taken.
  size_t announce(const v1::AnnounceHandoffsRequest& request, Clock::time_point now = Clock::now());
  // Forgets expired announcements and answers (housekeeping).
  void expire(Clock::time_point now);
  // Cancels the calls in flight and waits for their callbacks; later lookups answer at once.
  void stop();

 private:
  struct Query;
  struct Lookup {
    std::vector<Done> waiting;
    size_t outstanding = 0;
    size_t asked = 0;
    size_t unanswered = 0;
    bool held = false;
  };
  struct Answer {
    grpc::Status status;
    Clock::time_point until;
  };
  struct Announced {
    std::string sender;
    uint64_t revision = 0;
    Clock::time_point until;
  };

  void answered(const std::shared_ptr<Query>& query, const grpc::Status& status);
  grpc::Status verdict(const std::string& scene, const Lookup& lookup) const;

  const PeerRing& peers_;
  rpc::ChannelPool& channels_;
  ServerMetrics& metrics_;

  std::mutex mutex_;
  std::condition_variable idle_;
  bool stopping_ = false;
  std::map<std::string, Lookup> lookups_;
  std::vector<std::shared_ptr<Query>> in_flight_;
  std::map<std::string, Answer> answers_;
  std::map<std::string, Announced> announced_;
};

}  // namespace slamcast::model_server
