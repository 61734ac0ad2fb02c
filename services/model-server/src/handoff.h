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

#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>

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
  ~PeerRing();
  PeerRing(const PeerRing&) = delete;
  PeerRing& operator=(const PeerRing&) = delete;

  // This server's entry (set once, before serving).
  void set_self(std::string self) { self_ = std::move(self); }
  const std::string& self() const { return self_; }
  // nullptr until the spec was resolved once.
  std::shared_ptr<const rpc::HashRing> ring() const;
  // The scene's owner; nullopt while unresolved or empty.
  std::optional<std::string> owner(std::string_view scene) const;
  // Called (on a resolver thread) after the ring changed or was resolved the first time.
  void on_change(std::function<void()> callback);

 private:
  void adopt(std::unique_ptr<rpc::BackendDirectory> directory);
  void retry_loop();

  const rpc::BackendSpec spec_;
  const std::chrono::milliseconds interval_;
  std::string self_;
  mutable std::mutex mutex_;
  std::condition_variable stop_cv_;
  bool stopping_ = false;
  std::shared_ptr<rpc::BackendDirectory> directory_;
  std::mutex callback_mutex_;  // held while on_change_ runs, so that clearing it waits
  std::function<void()> on_change_;
  std::thread retry_;
};

class HandoffCall;

class HandoffSender {
 public:
  // Messages sent ahead of the acknowledgements.
  static constexpr uint64_t kWindow = 8;

  HandoffSender(ServiceContext& context, PeerRing& peers, rpc::ChannelOptions channel);
  ~HandoffSender();
  HandoffSender(const HandoffSender&) = delete;
  HandoffSender& operator=(const HandoffSender&) = delete;

  void start();
  // Cancels a handoff in progress (the copy stays) and joins the thread.
  void stop();
  // Look at the scenes soon (an Ingest call ended, the ring changed).
  void nudge();

 private:
  enum class Outcome { kCompleted, kRefused, kFailed };
  struct Retry {
    Clock::time_point next;
    rpc::Backoff backoff;
  };

  void loop();
  void round();
  Outcome hand_off(const std::shared_ptr<Scene>& scene, const std::string& owner);
  // Deletes the copy when the scene is still exactly as it was handed off; false otherwise.
  bool drop(const std::shared_ptr<Scene>& scene, const SceneState& state, uint64_t model_version);
  // Waits for `condition` (or stop), up to `deadline`; false on stop or timeout.
  template <class Condition>
  bool wait_until(Clock::time_point deadline, Condition condition);

  ServiceContext& context_;
  PeerRing& peers_;
  rpc::ChannelPool channels_;
  const std::chrono::milliseconds interval_;

  std::mutex mutex_;
  std::condition_variable cv_;
  bool stopping_ = false;
  bool nudged_ = false;
  bool ring_changed_ = false;
  std::shared_ptr<HandoffCall> active_;  // for stop()
  std::map<std::string, Retry> retries_;  // loop thread only
  std::thread thread_;
};

}  // namespace slamcast::model_server
