#pragma once
// The gRPC server bootstrap every slamcast service uses: listening address (port 0 picks a free
// port), optional TLS (and mutual TLS: client certificates required, optionally of listed
// identities only; TLS files re-read while running, for certificate rotation), message size
// limits, keepalive, the standard health service
// (grpc.health.v1, one serving status per registered service), server reflection, and a
// graceful drain: health turns NOT_SERVING, drain hooks ask long-lived streams to finish, the
// server stops accepting calls and gives running calls until the drain deadline, then cancels
// what is left.
//
// The services must outlive the ServerRunner (declare them first).

#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <grpcpp/generic/async_generic_service.h>
#include <grpcpp/impl/service_type.h>
#include <grpcpp/server.h>
#include <grpcpp/server_builder.h>

#include "slamcast/rpc/happens_before.h"
#include "slamcast/rpc/tls.h"

namespace slamcast::rpc {

// The first statement of a unary or server-streaming handler: `const rpc::HandlerScope handler;`
// (bidirectional streams need none, rpc::ServerBidiStream does it in OnDone). Under
// ThreadSanitizer it makes what the handler did visible once ServerRunner's drain returned, as
// gRPC orders it in uninstrumented code (happens_before.h). Empty otherwise.
class HandlerScope {
 public:
  HandlerScope() {}
  ~HandlerScope() { SLAMCAST_HAPPENS_BEFORE(&detail::calls_done_key); }
  HandlerScope(const HandlerScope&) = delete;
  HandlerScope& operator=(const HandlerScope&) = delete;
};

class Metrics;

struct ServerOptions {
  // HOST:PORT to listen on; port 0 picks a free port (see ServerRunner::port()).
  std::string listen = "0.0.0.0:50051";
  // PEM certificate chain and private key; both empty = plaintext, both set = TLS.
  std::string tls_cert_file;
  std::string tls_key_file;
  // PEM roots of client certificates (mutual TLS, needs the two above): when set, a client must
  // present a certificate signed by them or its handshake fails (UNAVAILABLE); empty = no client
  // certificate asked for.
  std::string tls_client_ca_file;
  // How often the three files above are re-read while serving (certificate rotation): new
  // handshakes use new files once they pass the start checks; a broken version (half-written,
  // key of another certificate) is logged, counted and ignored, the last good one stays in use.
  // 0 = read once at start.
  std::chrono::milliseconds tls_reload_interval{std::chrono::seconds(60)};
  // Client identities admitted (rules of client_identity.h; needs tls_client_ca_file): a call
  // from another certificate of the client CA fails with PERMISSION_DENIED. Empty: every
  // certificate the client CA signed.
  std::vector<std::string> tls_client_allow;
  // Largest message received or sent.
  int max_message_bytes = 64 << 20;
  // Server-initiated keepalive pings on idle connections, and how long to wait for the ack.
  std::chrono::milliseconds keepalive_time{std::chrono::seconds(30)};
  std::chrono::milliseconds keepalive_timeout{std::chrono::seconds(10)};
  // Clients may ping this often without data (their keepalive time must not be shorter).
  std::chrono::milliseconds min_client_ping_interval{std::chrono::seconds(5)};
  // How long a drain lets running calls finish before cancelling them.
  std::chrono::milliseconds drain_timeout{std::chrono::seconds(10)};
  // Print "listening on HOST:PORT" on stdout once serving.
  bool announce = true;
};

class ServerRunner {
 public:
  // With metrics: slamcast_tls_reloads_total{result="applied"|"rejected"},
  // slamcast_tls_certificate_expiry_timestamp_seconds and slamcast_tls_client_denied_total
  // (calls refused by tls_client_allow). `metrics` must outlive the runner.
  explicit ServerRunner(ServerOptions options, Metrics* metrics = nullptr);
  // Shuts down with no drain time if still running.
  ~ServerRunner();
  ServerRunner(const ServerRunner&) = delete;
  ServerRunner& operator=(const ServerRunner&) = delete;

  // Registers a generated service (sync, async or callback) whose health status is reported
  // under its full name: add_service(&explore, slamcast::v1::Explore::service_full_name()).
  void add_service(grpc::Service* service, std::string full_name);
  // Serves every method no registered service claims (a relay). Health: only "" (the server).
  void add_generic_service(grpc::CallbackGenericService* service);
  // Runs first thing in a drain, e.g. to finish long-lived streams with UNAVAILABLE so that
  // clients reconnect elsewhere. Hooks must not block for long.
  void add_drain_hook(std::function<void()> hook);
  // Last-minute builder settings (interceptors, resource quota, extra channel arguments).
  void configure(std::function<void(grpc::ServerBuilder&)> configure);

  // Builds and starts the server, then prints "listening on HOST:PORT" (announce) with the
  // bound port. Throws Error(kInvalidArgument) for bad options (a malformed tls_client_allow
  // rule) or TLS files that are unreadable or hold no PEM certificate / key (rpc/tls.h), and
  // Error(kUnavailable) when the address cannot be bound.
  void start();

  // The bound port and "HOST:PORT" with it (after start()).
  int port() const { return port_; }
  const std::string& address() const { return address_; }
  grpc::Server& server() { return *server_; }

  // Per-service health status ("" is the whole server). Ignored once draining.
  void set_serving(const std::string& service, bool serving);

  // Graceful drain (see the top of this file), then shutdown; returns once the server stopped.
  // Thread-safe and idempotent: later callers wait for the first drain to end.
  void shutdown();
  // Blocks until shutdown() has completed.
  void wait();
  // Blocks until SIGTERM or SIGINT arrives (or another thread calls shutdown()), then drains.
  // Returns the signal number, 0 when no signal ended the wait.
  int run_until_signal();

 private:
  void drain(std::chrono::milliseconds timeout);
  std::shared_ptr<grpc::ServerCredentials> make_credentials();

  ServerOptions options_;
  Metrics* metrics_ = nullptr;
  std::shared_ptr<TlsFileWatcher> tls_watcher_;
  TlsFileWatcher::Subscription tls_subscription_;
  struct Registration {
    grpc::Service* service;
    std::string health_name;
  };
  std::vector<Registration> services_;
  grpc::CallbackGenericService* generic_service_ = nullptr;
  std::vector<std::function<void()>> drain_hooks_;
  std::vector<std::function<void(grpc::ServerBuilder&)>> configure_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::string address_;

  std::mutex mutex_;
  std::condition_variable changed_;
  enum class State { kIdle, kServing, kDraining, kStopped } state_ = State::kIdle;
};

}  // namespace slamcast::rpc
