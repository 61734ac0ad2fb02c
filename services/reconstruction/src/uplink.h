#pragma once
// The Ingest call of one capture session to the model server that owns its scene, kept alive
// across failures: every sequenced message (TSDF package, removal, end of scene) stays here
// until the model server acknowledges it as durable; after a reconnect the welcome's
// last_durable_sequence says what to resend. Reconnects back off exponentially; permanent
// errors (bad hello, voxel size mismatch, sequence gap, another source, data loss) end the
// uplink and are reported once.
//
// When the scene moves to another model server, the session opens a new uplink there (which
// starts with ClearScene) and the old one leaves: it tells its server (SceneMoved), half-closes
// and stops, dropping what was not acknowledged (the new owner gets the whole model anyway).
//
// Threads: a connection thread (connect, wait, back off); sends from any thread; the call's
// reactions run on gRPC threads and never block.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include <grpcpp/channel.h>

#include "slamcast/core/block_key.h"
#include "slamcast/rpc/client.h"
#include "slamcast/v1/ingest.grpc.pb.h"

namespace slamcast::reconstruction {

class IngestCall;

class IngestUplink : public std::enable_shared_from_this<IngestUplink> {
 public:
  struct Options {
    v1::IngestHello hello;
    std::shared_ptr<grpc::Channel> channel;
    uint64_t max_unacked_bytes = uint64_t{64} << 20;
    rpc::Backoff::Options backoff;
  };
  struct Handlers {
    std::function<void(const v1::TextureRequest&)> texture_request;
    std::function<void(const v1::ResetRequest&)> reset_request;
    // The durable sequence number advanced (on a gRPC thread).
    std::function<void(uint64_t durable)> acknowledged;
    // A permanent failure; the uplink has stopped.
    std::function<void(const grpc::Status&)> failed;
    // Payload bytes handed to gRPC (resends included).
    std::function<void(uint64_t bytes)> sent_bytes;
    std::function<void()> reconnected;
  };
  enum class WelcomeWait { kWelcomed, kTimedOut, kFailed };

  IngestUplink(Options options, Handlers handlers);
  ~IngestUplink();
  IngestUplink(const IngestUplink&) = delete;
  IngestUplink& operator=(const IngestUplink&) = delete;

  void start();
  // Cancels the call and stops reconnecting; unacknowledged messages are dropped.
  void stop();
  // The scene moved to `new_owner`: sends nothing more but a SceneMoved notice (when the call
  // is up), half-closes, waits up to `timeout` for the server to end the call, then stops.
  // Blocks; not on a gRPC thread.
  void leave(const std::string& new_owner, std::chrono::milliseconds timeout);

  // Sequenced messages: numbered 1, 2, ... in the order of these calls; returns the number.
  uint64_t send_blocks(v1::BlockBatch batch);
  uint64_t send_removal(uint64_t reset_id, const std::vector<BlockKey>& keys);
  uint64_t send_end();
  uint64_t send_clear();
  // Unsequenced, best effort (dropped while disconnected or when the call's queue is full).
  // The latest camera is also sent again after every welcome, so a new call (a reconnect, a
  // new owner) shows the camera at once.
  void send_camera(const v1::CameraUpdate& camera);
  void send_texture(const v1::TextureImage& image);

  // Whether unacknowledged payload bytes are below the limit.
  bool has_room() const;
  // Waits until has_room(), the uplink failed or stopped, or the timeout passed.
  bool wait_for_room(std::chrono::milliseconds timeout);
  WelcomeWait wait_welcome(std::chrono::milliseconds timeout);
  // After the end of scene is durable: waits until the call has ended cleanly (the model
  // server released the scene's source), false on timeout.
  bool wait_closed(std::chrono::milliseconds timeout);
  // Waits until `sequence` is durable; false on failure, stop or timeout.
  bool wait_durable(uint64_t sequence, std::chrono::milliseconds timeout);

  uint64_t durable() const;
  uint64_t unacked_bytes() const;
  bool connected() const;
  std::optional<grpc::Status> failure() const;

 private:
  friend class IngestCall;
  struct Pending {
    uint64_t sequence;
    v1::IngestRequest request;
    uint64_t bytes;
  };

  uint64_t enqueue(v1::IngestRequest&& request, uint64_t sequence_bytes);
  void connection_loop();
  void pump(uint64_t generation);
  void send_unsequenced(v1::IngestRequest&& request);
  void on_response(uint64_t generation, v1::IngestResponse& response);
  void on_call_done(uint64_t generation, const grpc::Status& status);
  void fail_locked(const grpc::Status& status);

  const Options options_;
  const Handlers handlers_;
  std::unique_ptr<v1::Ingest::Stub> stub_;

  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<Pending> unacked_;
  uint64_t unacked_bytes_ = 0;
  uint64_t next_sequence_ = 1;
  uint64_t durable_ = 0;
  // The current call: generation, readiness (welcomed), next sequence number to send on it.
  std::shared_ptr<IngestCall> call_;
  uint64_t generation_ = 0;
  bool ready_ = false;
  bool ever_welcomed_ = false;
  uint64_t welcomed_generation_ = 0;
  uint64_t next_send_ = 1;
  bool call_done_ = false;
  bool pumping_ = false;
  bool pump_again_ = false;
  bool stopping_ = false;
  bool leaving_ = false;  // leave(): no more sends, no reconnects
  std::optional<v1::CameraUpdate> latest_camera_;
  bool end_acknowledged_ = false;
  uint64_t end_sequence_ = 0;
  std::optional<grpc::Status> failure_;
  bool loop_over_ = false;
  std::chrono::steady_clock::time_point started_;
  std::mutex join_mutex_;
  std::thread thread_;
};

}  // namespace slamcast::reconstruction
