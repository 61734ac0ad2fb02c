#pragma once
// The two long-lived calls of the model server.
//
// Both keep messages that must arrive (errors, acknowledgements, texture and reset traffic)
// in a small overflow queue when the call's outbound queue is full and send them from
// on_writable(). Their mutexes are recursive because a send may run a reaction of the same
// stream on the calling thread; nothing else is locked while they call into gRPC.
//
// Lock order: a stream's mutex_, then the session's and scene's locks, the relay's, and last
// the rpc::ServerBidiStream's own (send, closed). A stream never calls into another stream
// with its mutex_ held: the relay's deliveries go from viewers to the source and back (texture
// and reset requests one way, images and errors the other), so that would deadlock.

#include <atomic>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "context.h"
#include "slamcast/model_server/frustum.h"
#include "slamcast/model_server/scene.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/explore.pb.h"
#include "slamcast/v1/ingest.pb.h"

namespace slamcast::model_server {

// Explore.Stream: one viewer. Block requests are answered in order; a request that arrives
// while the previous batch waits for room in the queue waits too (reads pause), so a slow
// viewer only slows itself and its blocks stay in its stream set meanwhile.
class ExploreStream final : public rpc::ServerBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  ExploreStream(grpc::CallbackServerContext* context, ServiceContext& service);
  ~ExploreStream() override;

  // A message that must arrive, from any thread (kept while the queue is full).
  void deliver(v1::ExploreResponse&& message);
  // A message that may be dropped when the queue is full (peer poses); true when queued.
  bool offer(v1::ExploreResponse&& message);
  uint64_t peer_id() const { return peer_id_.load(); }

 protected:
  void on_message(v1::ExploreRequest& request) override;
  void on_reads_done() override;
  void on_writable() override;
  void on_done() override;

 private:
  struct Queued {
    v1::BlockRequest request;
    Clock::time_point received;
  };

  void hello(const v1::ExploreHello& hello);
  void handle(v1::BlockRequest& request, Clock::time_point received);
  // With mutex_ held and no batch outstanding: answers the request.
  void serve_locked(const v1::BlockRequest& request, Clock::time_point received);
  // The batch for a request (keys leave the session's set here); throws Error for a bad request.
  v1::ExploreResponse make_batch(const v1::BlockRequest& request);
  void emit_locked(v1::ExploreResponse&& message, Clock::time_point received);
  void serve_waiting_locked();
  bool send_counted(v1::ExploreResponse& message, rpc::SendResult* result);
  static v1::ExploreResponse error_message(ErrorCode code, const std::string& text, uint64_t request_id);

  ServiceContext& service_;
  std::shared_ptr<Scene> scene_;
  std::shared_ptr<Session> session_;
  std::string name_;
  codec::CodecId codec_ = codec::CodecId::kMcCompact;
  std::atomic<uint64_t> peer_id_{0};
  SceneMetrics metrics_;

  std::recursive_mutex mutex_;
  bool greeted_ = false;      // hello seen
  bool ready_ = false;        // welcome sent
  bool busy_ = false;         // a batch is being built on the pool or waits for room
  bool reads_held_ = false;   // this class paused reads
  std::optional<std::pair<v1::ExploreResponse, Clock::time_point>> parked_;
  std::deque<Queued> waiting_;
  std::deque<v1::ExploreResponse> overflow_;
};

// Ingest.Stream: the capture source of a scene. Sequenced messages are applied on the scene's
// strand in order; at most kMaxInFlight wait there per call (reads pause beyond).
class IngestStream final : public rpc::ServerBidiStream<v1::IngestRequest, v1::IngestResponse> {
 public:
  static constexpr int kMaxInFlight = 8;

  IngestStream(grpc::CallbackServerContext* context, ServiceContext& service);
  ~IngestStream() override;

  // A message that must arrive (texture / reset requests, errors), from any thread.
  void deliver(v1::IngestResponse&& message);
  // Acknowledges `durable` (coalesced: only the newest pending ack is kept).
  void acknowledge(uint64_t durable);
  // Ends the call from the strand or the relay.
  void fail(const grpc::Status& status) { finish(status); }

  const std::string& source_id() const { return source_id_; }

  // Trailing metadata of a refused handoff: the revision the receiver holds (ingest.proto).
  static constexpr const char* kRevisionMetadata = "slamcast-scene-revision";

 protected:
  void on_message(v1::IngestRequest& request) override;
  void on_writable() override;
  void on_reads_done() override;
  void on_done() override;

 private:
  void hello(const v1::IngestHello& hello, const std::string& token);
  // On the strand: whether the hello may claim the scene; ends the call when not.
  bool admit(Scene& scene, const v1::IngestHello& hello);
  // On the strand, after a sequenced message was applied: the scene's new state (voxel size
  // after a clear, a capture's first change stamps a new revision, a handoff's end its own).
  void update_state(Scene& scene, const v1::IngestRequest& applied);
  void sequenced(v1::IngestRequest& request, Clock::time_point received);
  // On the strand.
  void apply(v1::IngestRequest& request, Clock::time_point received);
  // SceneMoved: the scene's viewers are sent to the new owner.
  void moved(Scene& scene, const v1::SceneMoved& notice);
  // On the strand, after jobs that were queued when a sequence was applied without a sync.
  void commit();
  void job_done();
  void send_locked(v1::IngestResponse&& message);

  ServiceContext& service_;
  std::shared_ptr<Scene> scene_;
  std::string source_id_;
  SceneMetrics metrics_;
  // Set by the claim on the strand, read there.
  SceneMeta meta_;                             // the hello's voxel size and truncation
  std::optional<v1::SceneHandoff> handoff_;    // a handoff call
  bool clears_ = false;                        // the hello announced ClearScene
  bool expect_clear_ = false;                  // the next sequenced message must be ClearScene
  bool stamped_ = false;                       // this call set the scene's revision

  std::recursive_mutex mutex_;
  bool greeted_ = false;
  bool ready_ = false;
  bool reads_held_ = false;
  int in_flight_ = 0;
  bool half_closed_ = false;
  std::deque<v1::IngestResponse> overflow_;
  std::deque<v1::IngestResponse> before_welcome_;  // delivered between claim_source and the welcome
  uint64_t pending_ack_ = 0;
  uint64_t sent_ack_ = 0;
  bool commit_pending_ = false;  // a commit() job is on the strand
};

}  // namespace slamcast::model_server
