#pragma once
// The stateless public gateway: serves slamcast.v1.Explore and slamcast.v1.Capture (and
// slamcast.v1.Admin for admin tokens, see src/admin.h), checks each stream's bearer token
// (scene, role, expiry), routes the stream by the scene id of its hello to the replica that owns
// the scene (consistent hashing, rpc::HashRing) and relays it there as raw bytes with
// backpressure in both directions.
//
// Per stream:
//  * the token is checked when the call starts (missing, malformed, forged, expired:
//    UNAUTHENTICATED), the hello's scene and the service's role after the first message (wrong
//    scene or role: PERMISSION_DENIED; a first message that is not a valid hello:
//    INVALID_ARGUMENT);
//  * the backend call carries the client's token and deadline; its status is the client's
//    status (an unreachable backend: UNAVAILABLE, so the client retries, possibly through
//    another gateway);
//  * every client message after the hello takes a token of a per-stream bucket
//    (max_requests_per_second; exhausted: RESOURCE_EXHAUSTED); messages over the server's
//    message limit are refused by gRPC with RESOURCE_EXHAUSTED;
//  * at most `queue` messages/bytes wait in the gateway per direction: a full queue pauses
//    reading from the sender (HTTP/2 flow control then holds the sender back).
// The gateway keeps no session state: Explore sessions live in the model server, so a viewer
// whose gateway dies reconnects through any other replica with its session id.
// On drain, Explore streams end at once with UNAVAILABLE (viewers resume elsewhere); Capture
// streams may run until the drain deadline.

#include <chrono>
#include <memory>
#include <string>

#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/cli.h"
#include "slamcast/rpc/metrics.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/stream.h"

namespace slamcast::gateway {

struct GatewayOptions {
  // rpc::parse_backend_spec syntax: "HOST:PORT[,HOST:PORT...]" or "dns:///NAME:PORT"; empty = none.
  std::string model_server;
  std::string reconstruction;
  // Plaintext by default (an internal network): --model-server-tls..., --reconstruction-tls...
  rpc::ClientTlsFlags model_server_tls;
  rpc::ClientTlsFlags reconstruction_tls;
  // How often the backend TLS files are re-read (rotation; --tls-reload-interval); 0 = once.
  std::chrono::milliseconds tls_reload_interval{std::chrono::seconds(60)};
  // How often dns:/// names are resolved again.
  std::chrono::milliseconds resolve_interval{std::chrono::seconds(10)};
  // Verifies the bearer tokens.
  std::shared_ptr<const rpc::TokenSecret> token_secret;
  // Client messages per second and stream after the hello (token bucket, one second of burst);
  // 0 = no limit.
  double max_requests_per_second = 200;
  // Per stream and direction.
  rpc::QueueLimits queue{16, 1 << 20};
  // Largest message to and from backends.
  int max_message_bytes = 64 << 20;
  // Relayed streams that share one connection to a backend (slamcast/gateway/connection_pool.h).
  int streams_per_backend_connection = 4;
};

class Gateway {
 public:
  static constexpr const char* kExploreMethod = "/slamcast.v1.Explore/Stream";
  static constexpr const char* kCaptureMethod = "/slamcast.v1.Capture/Stream";

  // Throws Error(kInvalidArgument) for bad options (no token secret, malformed backend lists,
  // inconsistent TLS settings, TLS files that are unreadable or no PEM certificate / key; named
  // by their flags).
  Gateway(GatewayOptions options, rpc::Metrics& metrics);
  ~Gateway();
  Gateway(const Gateway&) = delete;
  Gateway& operator=(const Gateway&) = delete;

  // Registers both services and the drain hook; before server.start(). The gateway must
  // outlive the server.
  void add_to(rpc::ServerRunner& server);
  // After server.start(): keeps each service's health NOT_SERVING while it has no backend.
  void report_health(rpc::ServerRunner& server);

  // Client streams open now (both services).
  size_t open_streams() const;
  // Calls to backends alive now (relayed streams, ListScenes fan-out). They end soon after their
  // client streams; the destructor waits for them (up to 10 s) before it closes the connections.
  size_t backend_calls() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace slamcast::gateway
