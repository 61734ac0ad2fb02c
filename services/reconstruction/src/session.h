#pragma once
// One capture session: a fusion pipeline, the frames waiting for it (at most `frame_queue`
// besides the one being fused; more are dropped and counted), the acknowledgements in frame
// order, and the stream of packages to the model server.
//
// Threads: the capture call's reactions hand in frames, texture answers and the end of
// capture (never blocking); the fusion thread builds the pipeline, decodes and fuses frames and
// runs resets; the streamer thread takes packages out of the stream set at the package rate,
// encodes them and gives them to the uplink (which keeps them until they are durable), and at
// the end flushes everything and waits for the model server's last acknowledgement.
//
// Migration: move_to() (the model-server ring gave the scene to another replica) opens a new
// uplink to the new owner that starts with ClearScene, queues the pipeline's whole model into
// the stream set (so the streamer sends all of it there, then the changes as before) and lets
// the old uplink leave with a SceneMoved notice. Package extraction, resets and the switch are
// ordered by one mutex, so every block and removal after the switch goes to the new owner; an
// end of capture in progress starts over there.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/channel.h>

#include "metrics.h"
#include "slamcast/fusion/pipeline.h"
#include "slamcast/reconstruction/config.h"
#include "slamcast/reconstruction/frame_decoder.h"
#include "slamcast/reconstruction/placement.h"
#include "slamcast/reconstruction/server.h"
#include "slamcast/v1/capture.pb.h"
#include "uplink.h"

namespace slamcast::reconstruction {

using Clock = std::chrono::steady_clock;

class CaptureStream;

struct SessionParams {
  std::string id;
  v1::CaptureHello hello;
  CaptureCamera camera;
  fusion::FusionOptions fusion;
  std::optional<int> cuda_device;  // nullopt: CPU backend
  bool cpu_fallback = false;       // --device auto: use the CPU when the CUDA pipeline cannot be built
  uint64_t gpu_bytes = 0;          // reserved on cuda_device
  std::string model_server_address;  // the scene's owner when the session started
  std::shared_ptr<grpc::Channel> model_server;
};

class CaptureSession : public std::enable_shared_from_this<CaptureSession> {
 public:
  CaptureSession(SessionParams params, const ReconstructionConfig& config, ServiceMetrics& metrics);
  ~CaptureSession();
  CaptureSession(const CaptureSession&) = delete;
  CaptureSession& operator=(const CaptureSession&) = delete;

  // Starts the threads. Once the pipeline exists and the model server welcomed the session
  // (or welcome_timeout passed), `ready` runs with OK and the effective backend, or with the
  // error that ends the capture call.
  void start(std::shared_ptr<CaptureStream> call, std::function<void(const grpc::Status&)> ready);

  // From the call's reactions.
  void submit(v1::RgbdFrame&& frame, Clock::time_point arrival);
  void texture_answer(v1::TextureImage&& image);
  void end_of_capture(uint64_t last_sequence);
  // The call is gone (cancelled, broken, or half-closed without EndOfCapture): the session
  // still fuses what it accepted and delivers every block, but sends nothing more.
  void detach();

  // The scene's owner is now `address`: the uplink moves there (see the top of this file).
  // False when it is there already or the session delivered everything (or ended). Any thread.
  bool move_to(const std::string& address, std::shared_ptr<grpc::Channel> channel);
  // The address of the model server the session streams to now.
  std::string model_server() const;

  // Stops everything now (server shutdown); blocks that are not durable are lost.
  void stop();
  // Waits until the session has delivered everything or stopped.
  bool wait_done(std::chrono::milliseconds timeout);
  bool done() const { return done_.load(); }

  const std::string& id() const { return params_.id; }
  const std::string& scene() const { return params_.hello.scene_id(); }
  const std::string& backend() const { return backend_; }
  const SessionParams& params() const { return params_; }
  size_t stream_set_size() const;
  uint64_t unacked_bytes() const;

 private:
  struct QueuedFrame {
    v1::RgbdFrame frame;
    Clock::time_point arrival;
    uint64_t slot = 0;
    dataset::Frame decoded;  // filled by the decode thread
  };
  struct AckSlot {
    uint64_t id;
    bool ready = false;
    v1::CaptureResponse response;
  };
  struct PackageTiming {
    uint64_t sequence;
    Clock::time_point newest_arrival;
  };

  // An uplink to `channel` for the session's epoch'th owner (source id per epoch, so that
  // sequence numbers at an owner never mix with those of an earlier stay there).
  std::shared_ptr<IngestUplink> make_uplink(uint64_t epoch, std::shared_ptr<grpc::Channel> channel);
  std::shared_ptr<IngestUplink> uplink() const;
  uint64_t epoch() const;
  void fusion_loop();
  void decode_loop();
  void stream_loop();
  bool build_pipeline();
  void fuse(QueuedFrame& queued);
  // Answers a frame that could not be decoded or fused: REJECTED with the error.
  void reject(const QueuedFrame& queued, const Error& error);
  void run_reset(const v1::ResetRequest& request);
  // Sends one package; false when the stream set was empty.
  bool send_package();
  // Why the session cannot deliver any more (uplink failure, stop); nullopt while it can.
  std::optional<std::string> stop_reason() const;
  void on_acknowledged(uint64_t epoch, uint64_t durable);
  void on_uplink_failed(const grpc::Status& status);
  void on_texture_request(const v1::TextureRequest& request);
  void on_reset_request(const v1::ResetRequest& request);
  void finish_session(bool complete, const std::string& error);

  // With mutex_ held: an acknowledgement in frame order.
  uint64_t reserve_slot_locked();
  void complete_slot_locked(uint64_t slot, v1::CaptureResponse&& response);
  // Moves the acknowledgements that are ready, in frame order, to the outbox.
  void flush_acks_locked();
  // Sends what the outbox holds to the call. Several threads post; one delivers at a time and
  // takes the outbox whole, so messages reach the client in the order they were posted.
  void deliver_outbox();
  void post(v1::CaptureResponse&& response);
  v1::CaptureResponse frame_ack(uint64_t sequence, v1::FrameResult result) const;
  std::shared_ptr<CaptureStream> call() const;

  const SessionParams params_;
  const ReconstructionConfig& config_;
  ServiceMetrics& metrics_;
  std::string backend_;
  std::unique_ptr<fusion::FusionPipeline> pipeline_;
  std::function<void(const grpc::Status&)> ready_;

  // The uplink to the scene's current owner; taken after order_mutex_, before mutex_.
  mutable std::mutex uplink_mutex_;
  std::shared_ptr<IngestUplink> uplink_;
  std::string owner_;
  uint64_t epoch_ = 0;             // migrations so far
  bool uplink_started_ = false;    // the fusion thread started the uplinks (pipeline built)
  bool delivered_ = false;         // the end of scene is durable at the owner: no more moves
  std::vector<std::thread> departures_;  // old uplinks leaving their servers

  std::mutex delivery_mutex_;  // taken before mutex_, never while holding it
  mutable std::mutex mutex_;
  std::condition_variable wake_;  // fusion thread: frames, resets, end, stop
  std::shared_ptr<CaptureStream> call_;
  std::deque<QueuedFrame> frames_;   // received, waiting for the decode thread
  std::deque<QueuedFrame> decoded_;  // decoded, waiting for the fusion thread
  // Frames fused already, whose buffers the decode thread fills again (no fresh pages).
  std::vector<dataset::Frame> spare_frames_;
  bool decoder_done_ = false;
  std::deque<v1::ResetRequest> resets_;
  std::deque<AckSlot> acks_;
  uint64_t next_slot_ = 0;
  std::deque<v1::CaptureResponse> outbox_;  // posted, not yet handed to the call
  uint32_t in_flight_ = 0;        // accepted and not yet acknowledged
  uint64_t last_sequence_ = 0;
  bool any_sequence_ = false;
  bool ending_ = false;           // no more frames; fuse what is queued, then flush
  bool completion_wanted_ = false;  // EndOfCapture seen: send CaptureComplete
  bool stopping_ = false;
  uint64_t received_ = 0, fused_ = 0, dropped_ = 0, rejected_ = 0, lost_ = 0;
  bool last_pose_valid_ = false;
  std::string failure_;
  Pose last_pose_;
  std::optional<v1::CameraUpdate> last_camera_;  // for a new owner
  v1::TrackingState tracking_ = v1::TRACKING_STATE_INITIALIZING;
  bool first_frame_ = true;
  // The newest fused frame's colour, for texture requests the service answers.
  std::optional<v1::TextureImage> latest_texture_;
  std::vector<double> frame_latencies_;

  // Streamer state.
  std::mutex stream_mutex_;
  std::condition_variable stream_wake_;
  bool fusion_finished_ = false;  // pipeline.finish() ran: flush everything
  std::mutex order_mutex_;        // package extraction + enqueue vs. reset + removal
  std::atomic<int64_t> newest_fused_arrival_{0};  // Clock ticks of the newest fused frame's arrival
  std::mutex timing_mutex_;
  std::deque<PackageTiming> timings_;
  std::vector<double> ack_latencies_;
  uint64_t packages_ = 0, blocks_sent_ = 0, payload_bytes_ = 0;
  std::atomic<uint64_t> reconnects_{0};

  std::atomic<bool> pipeline_ready_{false};
  std::atomic<bool> reported_{false};
  std::atomic<bool> done_{false};
  std::mutex done_mutex_;
  std::condition_variable done_cv_;
  std::thread fusion_thread_;
  std::thread decode_thread_;
  std::thread stream_thread_;
};

}  // namespace slamcast::reconstruction
