#pragma once
// The exploration client SDK: one viewer session of a scene, through the gateway or straight to
// a model server (protos/slamcast/v1/explore.proto).
//
//   slamcast::client::ExploreOptions options;
//   options.channel.target = "gateway.example:50051";
//   options.channel.bearer_token = token;        // minted by slamcast-token, role explore
//   options.scene = "lab";
//   slamcast::client::ExploreClient client(options);
//   client.start();                               // first welcome, or Error (bad token, ...)
//   client.wait_complete(std::chrono::minutes(5));
//   slamcast::mc::write_glb("lab.glb", client.model().mesh());
//
// Threads: a request loop (connects, reconnects with exponential backoff and resumes the
// session by its id, sends block requests at an adaptive rate and size, own poses), a decoding
// thread that applies batches to the local model in order and acknowledges them, and a meshing
// pool. Delivery is at least once across reconnects (the batch acknowledgements of the
// protocol), so after any number of cut connections the local model ends equal to the server's.
//
// Errors: start() throws slamcast::Error — kUnauthenticated (missing, forged or expired token),
// kPermissionDenied (token for another scene or role), kNotFound (the server holds no such scene;
// with wait_for_scene the client waits for a capture to create it), kInvalidArgument (bad scene
// id, bad options), kUnavailable (no server answered within start_timeout), kFailedPrecondition
// (the session is in use by another client). The same codes end the client later (failure(),
// wait_complete() rethrows); anything else (broken connection, server restart, gateway drain)
// is retried. A session id the server no longer knows starts a fresh session: the local model
// is dropped and status().resumed is false. A state file that does not parse is
// kInvalidArgument (from start()).

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <future>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "slamcast/client/model_store.h"
#include "slamcast/client/rate_control.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/core/camera.h"
#include "slamcast/core/error.h"
#include "slamcast/core/math.h"
#include "slamcast/rpc/client.h"

namespace slamcast::client {

enum class Strategy { kGenerationOrder, kVisibleFirst, kRandom };

struct ExploreOptions {
  rpc::ChannelOptions channel;  // target (gateway or model server), TLS, bearer token
  std::string scene;
  std::string client_name = "slamcast-client";
  // Resume this session (Welcome.session_id of an earlier run); empty: a fresh session.
  std::string session_id;
  // Resuming: the last batch the local model holds (0 = none); see ExploreClient::applied_batch().
  uint64_t acknowledged_batch = 0;
  // A file written by ExploreClient::save_state(): when it exists, start() resumes its session
  // with its local model (session_id must then be empty or the same).
  std::filesystem::path state_file;
  // The MC codec to ask for; nullopt: the server's default.
  std::optional<codec::CodecId> codec;
  Strategy strategy = Strategy::kGenerationOrder;
  RateLimits rate;
  size_t meshing_threads = 1;
  // Reconnects: delays between attempts.
  rpc::Backoff::Options backoff{std::chrono::milliseconds(200), std::chrono::seconds(5), 2.0, 0.2};
  // start(): how long to try before giving up with kUnavailable.
  std::chrono::milliseconds start_timeout{std::chrono::seconds(15)};
  // Waiting for a welcome on one attempt.
  std::chrono::milliseconds welcome_timeout{std::chrono::seconds(10)};
  // NOT_FOUND (no capture created the scene yet) is retried instead of failing.
  bool wait_for_scene = false;
  // Own poses are sent at most this often (latest wins).
  double pose_rate_hz = 10;
};

// Another participant of the scene: the capture camera or another viewer.
struct Peer {
  enum class Kind { kCaptureCamera, kViewer };
  uint64_t id = 0;
  Kind kind = Kind::kViewer;
  std::string name;
  // Camera-to-world; empty until the peer has sent one (a viewer that just joined), or when the
  // server relayed a malformed one.
  std::optional<Pose> pose;
  std::optional<Intrinsics> intrinsics;  // empty when the peer sent none (or a malformed one)
  double timestamp = 0;                  // seconds, the peer's clock
  // Capture camera: its capture streams now; false: where the capture that made the model ended.
  bool live = false;
};

// The capture camera's colour image (projective texturing), decoded to RGB8.
struct Texture {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;  // row-major RGB8
  Intrinsics intrinsics;
  Pose pose;  // camera-to-world of the colour camera
  double timestamp = 0;
};

struct ClientStatus {
  bool connected = false;
  std::string session_id;
  uint64_t peer_id = 0;
  bool resumed = false;       // the last welcome resumed the session
  uint64_t connects = 0;      // welcomes received
  uint64_t fresh_starts = 0;  // welcomes that started a fresh session (local model dropped)
  uint64_t batches = 0;
  uint64_t blocks_received = 0;
  uint64_t removals_received = 0;
  uint64_t bytes_received = 0;  // serialized McBlockBatch bytes
  uint64_t applied_batch = 0;   // last batch_sequence applied to the local model
  size_t local_blocks = 0;
  uint64_t model_blocks = 0;    // MC blocks with surface at the server (last answer)
  uint64_t pending_blocks = 0;  // still queued for this session at the server (last answer)
  bool capture_active = false;
  // The last answer said the local model equals the server's and every block is meshed.
  bool complete = false;
  double request_rate_hz = 0;
  uint32_t request_blocks = 0;
  size_t backlog_blocks = 0;    // received but not yet meshed
  float voxel_size = 0;
  std::string last_error;       // the last transient error (retried)
};

class ExploreClient {
 public:
  // kInvalidArgument for bad options (empty target, invalid scene id, rate limits).
  explicit ExploreClient(ExploreOptions options);
  // stop().
  ~ExploreClient();
  ExploreClient(const ExploreClient&) = delete;
  ExploreClient& operator=(const ExploreClient&) = delete;

  // Starts the threads and waits for the first welcome (see the top of this file for errors).
  void start();
  // Leaves the scene (half-close; the session stays resumable at the server) and joins the
  // threads. Idempotent.
  void stop();

  // Drops the connection until resume() (app in the background, network switch); the session
  // and the local model are kept, and resume() catches up with what changed.
  void pause();
  void resume();

  // Waits until the local model equals the server's (status().complete) or the timeout passes;
  // rethrows failure().
  bool wait_complete(std::chrono::milliseconds timeout);
  // Waits until pred(status()) holds, the client failed or the timeout passed.
  bool wait_until(const std::function<bool(const ClientStatus&)>& pred, std::chrono::milliseconds timeout);

  ClientStatus status() const;
  // The error that ended the client, if any.
  std::optional<Error> failure() const;
  // The last batch applied to model(): with session_id, what a later run resumes from.
  uint64_t applied_batch() const;
  // Writes session id, last applied batch and the local model (mc-compact) to `file`
  // atomically, for a later process to resume with ExploreOptions::state_file.
  // Error(kUnavailable) when the file cannot be written.
  void save_state(const std::filesystem::path& file) const;

  ModelStore& model();
  const ModelStore& model() const;

  // Own pose (camera-to-world) and, optionally, intrinsics: shown to the other viewers; also the
  // view of visible-first requests (with `near`/`far`).
  void set_pose(const Pose& pose, std::optional<Intrinsics> intrinsics = std::nullopt, float near = 0.1f,
                float far = 10.0f);
  // The other participants now (the capture camera, live while a capture runs, else where the
  // capture that made the model ended; other viewers).
  std::vector<Peer> peers() const;
  // The capture camera as last seen with a pose, also after the capture ended.
  std::optional<Peer> last_capture_camera() const;

  // The capture camera's current colour image; the future fails with kFailedPrecondition when
  // no capture runs, kUnavailable when the connection broke first.
  std::future<Texture> request_texture();
  // Deletes the model inside `region` so that it is captured again; the future holds the
  // number of blocks deleted (their removals then arrive like any other change).
  std::future<uint32_t> reset_region(const Box& region);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace slamcast::client
