#pragma once
// Handoffs (ingest.proto, step 7): the model-server ring as this server sees it, and the
// sender that moves the stored copies of scenes this server no longer owns to their owners.
//
// The sender runs on a thread of its own, one handoff at a time: every --handoff-interval (and
// soon after the ring changed or an Ingest call ended) it looks at every scene it holds; a
// scene whose owner is another server and into which no Ingest call streams is sent there
// whole (ClearScene, its TSDF blocks in key order, the camera, EndOfScene) over one Ingest
// call, at most kWindow messages ahead of the acknowledgements and within
// --handoff-max-bytes-per-second. Once the owner acknowledged EndOfScene (and ended the call
// with OK), or refused the copy with ALREADY_EXISTS because it holds the scene at a revision
// as new, the copy here is deleted on the scene's strand, unless something changed it
// meanwhile. Anything else (the owner unreachable, busy, not owning the scene in its own ring,
// a broken call, a capture claiming the scene here) keeps the copy; that scene is tried again
// with exponential backoff, from the interval up to 16 times it, at once after a ring change.
// A copy whose live capture moved away (SceneMoved) waits a few seconds first: the capture is
// about to clear the scene at the owner and resend its model, which then refuses this copy.
// A scene some server asked about (FindScene: a viewer waits for it there) goes first.
//
// Announcements (ingest.proto, step 8): a second thread tells each owner which copies wait to
// be handed to it (AnnounceHandoffs), right after a ring change and every --handoff-interval
// while they wait, so that the owner's viewers are told to retry rather than NOT_FOUND, also
// while the handoffs of other scenes run.

#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include <prometheus/counter.h>

#include "context.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/routing.h"

namespace slamcast::model_server {

// The ring of --peers. A DNS name or file that cannot be resolved at start is tried again
// every resolve interval (the server serves meanwhile, without handoffs). Thread-safe.
class PeerRing {
 public:
  // Error(kInvalidArgument) for a malformed spec.
  PeerRing(const std::string& spec, std::chrono::milliseconds resolve_interval);
  PeerRing(const PeerRing&) = delete;
  PeerRing& operator=(const PeerRing&) = delete;

  // This server's entry (set once, before serving).
  void set_self(std::string self) { self_ = std::move(self); }
  const std::string& self() const { return self_; }
  // nullptr until the spec was resolved once.
  std::shared_ptr<const rpc::HashRing> ring() const;
  // The scene's owner; nullopt while unresolved or empty.
  std::optional<std::string> owner(std::string_view scene) const;
  // The servers to ask where a scene is: the ring's, and those that left it in the last
  // kDepartedMemory (a leaving replica hands its scenes over from outside the ring), less
  // this one.
  std::vector<std::string> others() const;
  static constexpr auto kDepartedMemory = std::chrono::minutes(10);
  // Called (on a resolver thread) after the ring changed or was resolved the first time.
  void on_change(std::function<void()> callback);

 private:
  // Notes who left the ring and who is in it now.
  void note(const rpc::HashRing& ring);

  std::string self_;
  mutable std::mutex mutex_;
  std::vector<std::string> members_;                  // of the ring noted last
  std::map<std::string, Clock::time_point> departed_;  // address -> when it left
  std::mutex callback_mutex_;  // held while on_change_ runs, so that clearing it waits
  std::function<void()> on_change_;
  // Last: destroyed first, so that no hook of it runs on the members above once they are gone.
  std::unique_ptr<rpc::RetryingDirectory> directory_;
};

class HandoffCall;

class HandoffSender {
 public:
  // Messages sent ahead of the acknowledgements.
  static constexpr uint64_t kWindow = 8;

  // `channels` (to the other model servers) is shared with the SceneLocator.
  HandoffSender(ServiceContext& context, PeerRing& peers, rpc::ChannelPool& channels);
  ~HandoffSender();
  HandoffSender(const HandoffSender&) = delete;
  HandoffSender& operator=(const HandoffSender&) = delete;

  void start();
  // Cancels a handoff in progress (the copy stays) and joins the thread.
  void stop();
  // Look at the scenes soon (an Ingest call ended, the ring changed).
  void nudge();
  // A viewer waits for the scene at another server: it goes first, at once (no backoff).
  void prefer(const std::string& scene);

 private:
  enum class Outcome { kCompleted, kRefused, kFailed };
  struct Retry {
    Clock::time_point next;
    rpc::Backoff backoff;
  };

  void loop();
  void round();
  void announce_loop();
  // Tells every owner which copies wait to be handed to it.
  void announce();
  Outcome hand_off(const std::shared_ptr<Scene>& scene, const std::string& owner);
  // Deletes the copy when the scene is still exactly as it was handed off (counting it in
  // `outcome`, when given, and in copies_dropped); false otherwise.
  bool drop(const std::shared_ptr<Scene>& scene, const SceneState& state, uint64_t model_version,
            prometheus::Counter* outcome = nullptr);
  // Waits for `condition` (or stop), up to `deadline`; false on stop or timeout.
  template <class Condition>
  bool wait_until(Clock::time_point deadline, Condition condition);

  ServiceContext& context_;
  PeerRing& peers_;
  rpc::ChannelPool& channels_;
  const std::chrono::milliseconds interval_;

  std::mutex mutex_;
  std::condition_variable cv_;
  bool stopping_ = false;
  bool nudged_ = false;
  bool ring_changed_ = false;
  bool announce_nudged_ = false;
  std::set<std::string> preferred_;
  std::shared_ptr<HandoffCall> active_;  // for stop()
  grpc::ClientContext* announcing_ = nullptr;  // the AnnounceHandoffs call in flight, for stop()
  std::map<std::string, Retry> retries_;  // loop thread only
  std::thread thread_;
  std::thread announcer_;
};

}  // namespace slamcast::model_server
