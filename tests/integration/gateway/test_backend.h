#pragma once
// A small real backend for the gateway tests: slamcast.v1.Explore and slamcast.v1.Capture over
// the real protos on a real loopback port, following the services' protocols in a scripted,
// deterministic way. It is a test peer standing in for the model server and the reconstruction
// service (the gateway's own logic is what the tests exercise).
//
// Explore: every scene has `model_blocks` blocks with deterministic bytes (block_bytes()); a
// session pulls them in order, max_blocks per BlockRequest, and keeps its position across
// calls (resume with Welcome.session_id, on the same backend only). Scripted hellos:
//   scene "missing"            -> NOT_FOUND
//   client_name "fail"         -> FAILED_PRECONDITION "scripted failure"
//   client_name "flood:BYTES"  -> after the Welcome, batches of BYTES payload are pushed as
//                                 fast as flow control lets them (request_id 1, 2, ...)
// Admin: ListScenes lists the scenes of this backend's sessions; GetScene answers for them
// (NOT_FOUND otherwise) with tsdf_blocks = model_blocks; ExportScene streams the scene's blocks
// in batches of max_blocks_per_batch (payload: their block_bytes()).
// Capture: hello -> CaptureAccepted, each frame -> FrameAck (FUSED), EndOfCapture ->
// CaptureComplete and OK. Scene "busy" -> ALREADY_EXISTS; device_name "stall" -> the backend
// stops reading after the hello (a backend that does not keep up).

#include <atomic>
#include <map>
#include <set>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "slamcast/rpc/server.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/admin.grpc.pb.h"
#include "slamcast/v1/capture.grpc.pb.h"
#include "slamcast/v1/explore.grpc.pb.h"

namespace slamcast::test {

// The bytes of block `index` of `scene` (64 bytes: the index, then a pattern of scene and index).
std::string block_bytes(const std::string& scene, uint64_t index);

struct BackendStats {
  std::atomic<int> explore_streams{0};
  std::atomic<int> capture_streams{0};
  std::atomic<int> resumed{0};
  std::atomic<int> cancelled{0};
  std::atomic<int> done{0};
  std::atomic<int> messages{0};  // client messages after the hello, both services
  std::atomic<size_t> flood_bytes{0};
  std::atomic<int> list_calls{0};  // Admin.ListScenes

  std::mutex mutex;
  std::vector<std::string> scenes;          // of every hello, in order
  std::vector<std::string> tokens;          // authorization metadata of every call
  std::vector<std::string> peers;           // the caller's address of every call
  std::vector<std::string> capture_scenes;
};

// The backend's server TLS: certificate and key (empty: plaintext), and the roots of the client
// certificates it requires (mutual TLS; empty: none asked for).
struct TestBackendTls {
  std::string cert_file;
  std::string key_file;
  std::string client_ca_file;
  std::vector<std::string> client_allow;  // rpc::ServerOptions::tls_client_allow
};

class TestBackend {
 public:
  // Listens on 127.0.0.1:`port` (0: any free port).
  explicit TestBackend(uint64_t model_blocks = 1000, int port = 0, const TestBackendTls& tls = {});
  ~TestBackend();

  const std::string& address() const { return address_; }
  int port() const { return server_->port(); }
  // Drains: open streams end with UNAVAILABLE.
  void stop();

  BackendStats stats;
  const uint64_t model_blocks;

  struct Session {
    std::mutex mutex;
    std::string scene;
    uint64_t next = 0;  // the next block to send
  };
  // The session `id` names when it exists for `scene` (resumed = true), else a new one whose id
  // is stored into `id`.
  std::shared_ptr<Session> session(const std::string& scene, std::string& id, bool& resumed);
  // The scenes of the sessions, sorted.
  std::vector<std::string> scenes();

 private:
  class ExploreService;
  class CaptureService;
  class AdminService;
  std::unique_ptr<ExploreService> explore_;
  std::unique_ptr<CaptureService> capture_;
  std::unique_ptr<AdminService> admin_;
  std::unique_ptr<rpc::ServerRunner> server_;
  std::string address_;
  std::mutex sessions_mutex_;
  std::map<std::string, std::shared_ptr<Session>> sessions_;
  int next_session_ = 0;
};

}  // namespace slamcast::test
