#include "slamcast/rpc/server.h"

#include <atomic>
#include <csignal>
#include <iostream>
#include <optional>
#include <string>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/auth_metadata_processor.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/security/tls_credentials_options.h>
#include <grpcpp/support/server_interceptor.h>
#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/address.h"
#include "slamcast/rpc/client_identity.h"
#include "slamcast/rpc/happens_before.h"
#include "slamcast/rpc/metrics.h"
#include "slamcast/rpc/tls.h"

namespace slamcast::rpc {
namespace {

// The signal handler only stores the signal number (lock-free atomics are async-signal-safe);
// run_until_signal polls it.
std::atomic<int> g_signal{0};
static_assert(std::atomic<int>::is_always_lock_free);

extern "C" void record_signal(int signo) { g_signal.store(signo); }

void enable_health_and_reflection() {
  static std::once_flag once;
  std::call_once(once, [] {
    grpc::EnableDefaultHealthCheckService(true);
    grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  });
}

int to_int_ms(std::chrono::milliseconds ms) { return static_cast<int>(ms.count()); }

double to_seconds(std::chrono::system_clock::time_point t) {
  return static_cast<double>(std::chrono::duration_cast<std::chrono::seconds>(t.time_since_epoch()).count());
}

// tls_client_allow, checked when a call's headers arrive, before any service sees the call.
// gRPC owns it (the credentials hold it), calls Process on its threads and drops it after the
// last call; the annotations tell ThreadSanitizer (happens_before.h).
class ClientIdentityCheck : public grpc::AuthMetadataProcessor {
 public:
  ClientIdentityCheck(ClientAllowList allow, prometheus::Counter* denied) : allow_(std::move(allow)), denied_(denied) {
    SLAMCAST_HAPPENS_BEFORE(this);
  }
  ~ClientIdentityCheck() override { SLAMCAST_HAPPENS_AFTER(&allow_); }

  bool IsBlocking() const override { return false; }  // no I/O: run inline

  grpc::Status Process(const InputMetadata& metadata, grpc::AuthContext* context, OutputMetadata*,
                       OutputMetadata*) override {
    SLAMCAST_HAPPENS_AFTER(this);
    auto denial = check(metadata, *context);
    SLAMCAST_HAPPENS_BEFORE(&allow_);
    if (!denial) return grpc::Status::OK;
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED, *denial);
  }

 private:
  std::optional<std::string> check(const InputMetadata& metadata, const grpc::AuthContext& context) const {
    const auto path = metadata.find(":path");
    const std::string method = path == metadata.end() ? "" : std::string(path->second.data(), path->second.size());
    auto denial = allow_.check(method, PeerIdentity::from(context));
    if (denial) {
      if (denied_ != nullptr) denied_->Increment();
      spdlog::warn("call refused: {}", *denial);
    }
    return denial;
  }

  const ClientAllowList allow_;
  prometheus::Counter* const denied_;
};

#if defined(SLAMCAST_TSAN)
// Under ThreadSanitizer only: gRPC asks interceptor factories first for every call it dispatches,
// on the thread that then runs the handler, before its own code reads the service's method
// table; so that thread sees what was set up before start() (happens_before.h). Adds no
// interceptor.
class DispatchAfterStart : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  grpc::experimental::Interceptor* CreateServerInterceptor(grpc::experimental::ServerRpcInfo*) override {
    SLAMCAST_HAPPENS_AFTER(&detail::server_started_key);
    return nullptr;
  }
};

// Under ThreadSanitizer only: server contexts are allocated and freed unseen (happens_before.h),
// because gRPC fills and uses them on its threads and frees them after the call in an order that
// only its library code's reference counts establish.
class UnseenContexts : public grpc::ContextAllocator {
 public:
  grpc::CallbackServerContext* NewCallbackServerContext() override {
    const GrpcCode unseen;
    return new grpc::CallbackServerContext();
  }
  grpc::GenericCallbackServerContext* NewGenericCallbackServerContext() override {
    const GrpcCode unseen;
    return new grpc::GenericCallbackServerContext();
  }
  void Release(grpc::CallbackServerContext* context) override {
    const GrpcCode unseen;
    delete context;
  }
  void Release(grpc::GenericCallbackServerContext* context) override {
    const GrpcCode unseen;
    delete context;
  }
};
#endif

}  // namespace

ServerRunner::ServerRunner(ServerOptions options, Metrics* metrics)
    : options_(std::move(options)), metrics_(metrics) {}

ServerRunner::~ServerRunner() { drain(std::chrono::milliseconds(0)); }

void ServerRunner::add_service(grpc::Service* service, std::string full_name) {
  services_.push_back({service, std::move(full_name)});
}

void ServerRunner::add_generic_service(grpc::CallbackGenericService* service) { generic_service_ = service; }

void ServerRunner::add_drain_hook(std::function<void()> hook) { drain_hooks_.push_back(std::move(hook)); }

void ServerRunner::configure(std::function<void(grpc::ServerBuilder&)> configure) {
  configure_.push_back(std::move(configure));
}

void ServerRunner::start() {
  {
    std::lock_guard lock(mutex_);
    if (state_ != State::kIdle) throw Error(ErrorCode::kFailedPrecondition, "server started twice");
  }
  const HostPort listen = parse_host_port(options_.listen);
  if (options_.tls_cert_file.empty() != options_.tls_key_file.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "TLS needs both a certificate file and a key file");
  }
  if (!options_.tls_client_ca_file.empty() && options_.tls_cert_file.empty()) {
    throw Error(ErrorCode::kInvalidArgument,
                "client certificates (--tls-client-ca) need the server's own TLS certificate and key (--tls-cert, "
                "--tls-key)");
  }
  if (!options_.tls_client_allow.empty() && options_.tls_client_ca_file.empty()) {
    throw Error(ErrorCode::kInvalidArgument,
                "--tls-client-allow names client certificate identities: it needs --tls-client-ca");
  }
  if (options_.tls_reload_interval.count() < 0) {
    throw Error(ErrorCode::kInvalidArgument, "--tls-reload-interval must not be negative");
  }
  if (options_.max_message_bytes <= 0) throw Error(ErrorCode::kInvalidArgument, "max message bytes must be > 0");
  std::shared_ptr<grpc::ServerCredentials> credentials = make_credentials();

  enable_health_and_reflection();
  grpc::ServerBuilder builder;
  int bound_port = 0;
  builder.AddListeningPort(format_host_port(listen.host, listen.port), credentials, &bound_port);
  builder.SetMaxReceiveMessageSize(options_.max_message_bytes);
  builder.SetMaxSendMessageSize(options_.max_message_bytes);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, to_int_ms(options_.keepalive_time));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, to_int_ms(options_.keepalive_timeout));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS,
                             to_int_ms(options_.min_client_ping_interval));
  // A second server on a busy fixed port must fail, not silently share it.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  for (const Registration& r : services_) builder.RegisterService(r.service);
  if (generic_service_ != nullptr) builder.RegisterCallbackGenericService(generic_service_);
#if defined(SLAMCAST_TSAN)
  std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> dispatch;
  dispatch.push_back(std::make_unique<DispatchAfterStart>());
  builder.experimental().SetInterceptorCreators(std::move(dispatch));
  builder.SetContextAllocator(std::make_unique<UnseenContexts>());
#endif
  for (const auto& configure : configure_) configure(builder);

  SLAMCAST_HAPPENS_BEFORE(&detail::server_started_key);
  server_ = builder.BuildAndStart();
  if (!server_ || bound_port == 0) {
    server_.reset();
    throw Error(ErrorCode::kUnavailable, "cannot listen on " + options_.listen);
  }
  port_ = bound_port;
  address_ = format_host_port(listen.host, port_);

  if (auto* health = server_->GetHealthCheckService()) {
    health->SetServingStatus("", true);
    for (const Registration& r : services_) health->SetServingStatus(r.health_name, true);
  }
  {
    std::lock_guard lock(mutex_);
    state_ = State::kServing;
  }
  if (options_.announce) {
    std::cout << "listening on " << address_ << std::endl;  // endl: tests and scripts wait for it
  }
  std::string security = options_.tls_cert_file.empty()         ? "plaintext"
                         : options_.tls_client_ca_file.empty() ? "TLS"
                         : options_.tls_client_allow.empty()   ? "TLS, client certificates required"
                                                               : "TLS, client certificates of listed identities required";
  if (tls_watcher_) security += ", files re-read every " + std::to_string(options_.tls_reload_interval.count()) + " ms";
  spdlog::info("gRPC server on {} ({})", address_, security);
}

std::shared_ptr<grpc::ServerCredentials> ServerRunner::make_credentials() {
  if (options_.tls_cert_file.empty()) return grpc::InsecureServerCredentials();
  const bool mutual = !options_.tls_client_ca_file.empty();
  const ClientAllowList allow(options_.tls_client_allow, "--tls-client-allow");
  prometheus::Gauge* expiry = nullptr;
  if (metrics_ != nullptr) {
    expiry = &metrics_->gauge("slamcast_tls_certificate_expiry_timestamp_seconds",
                              "notAfter of the server certificate in use (Unix time)");
  }

  std::shared_ptr<grpc::ServerCredentials> credentials;
  if (options_.tls_reload_interval.count() > 0) {
    TlsFiles files;
    files.cert_file = options_.tls_cert_file;
    files.key_file = options_.tls_key_file;
    files.ca_file = options_.tls_client_ca_file;
    files.cert_setting = "--tls-cert";
    files.key_setting = "--tls-key";
    files.ca_setting = "--tls-client-ca";
    tls_watcher_ = TlsFileWatcher::watch(files, options_.tls_reload_interval);
    grpc::experimental::TlsServerCredentialsOptions tls(tls_watcher_->provider());
    tls.watch_identity_key_cert_pairs();
    if (mutual) {
      tls.watch_root_certs();
      tls.set_cert_request_type(GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
    } else {
      tls.set_cert_request_type(GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE);
    }
    credentials = grpc::experimental::TlsServerCredentials(tls);
    if (metrics_ != nullptr) {
      expiry->Set(to_seconds(tls_watcher_->certificate_expiry()));
      auto& reloads = metrics_->counter_family("slamcast_tls_reloads_total",
                                               "Changed TLS files taken (applied) or refused as broken (rejected)");
      prometheus::Counter* applied = &reloads.Add({{"result", "applied"}});
      prometheus::Counter* rejected = &reloads.Add({{"result", "rejected"}});
      tls_subscription_ = tls_watcher_->subscribe([=](const TlsReloadEvent& event) {
        (event.applied ? applied : rejected)->Increment();
        expiry->Set(to_seconds(event.certificate_expiry));
      });
    }
  } else {
    PemKeyPair own = read_pem_key_pair(options_.tls_cert_file, "--tls-cert", options_.tls_key_file, "--tls-key");
    if (expiry != nullptr) expiry->Set(to_seconds(certificate_expiry(own.certificate_chain)));
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({std::move(own.private_key), std::move(own.certificate_chain)});
    if (mutual) {
      ssl.pem_root_certs = read_pem_certificates(options_.tls_client_ca_file, "--tls-client-ca");
      ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
    }
    credentials = grpc::SslServerCredentials(ssl);
  }
  if (!allow.empty()) {
    prometheus::Counter* denied = nullptr;
    if (metrics_ != nullptr) {
      denied = &metrics_->counter("slamcast_tls_client_denied_total",
                                  "Calls refused because the client certificate's identity is not allowed");
    }
    credentials->SetAuthMetadataProcessor(std::make_shared<ClientIdentityCheck>(allow, denied));
  }
  return credentials;
}

void ServerRunner::set_serving(const std::string& service, bool serving) {
  std::lock_guard lock(mutex_);
  if (state_ != State::kServing) return;
  if (auto* health = server_->GetHealthCheckService()) health->SetServingStatus(service, serving);
}

void ServerRunner::shutdown() { drain(options_.drain_timeout); }

void ServerRunner::drain(std::chrono::milliseconds timeout) {
  {
    std::unique_lock lock(mutex_);
    if (state_ == State::kIdle) {
      state_ = State::kStopped;
      changed_.notify_all();
      return;
    }
    if (state_ != State::kServing) {
      changed_.wait(lock, [&] { return state_ == State::kStopped; });
      return;
    }
    state_ = State::kDraining;
  }
  changed_.notify_all();
  spdlog::info("draining {} (up to {} ms)", address_, timeout.count());
  // NOT_SERVING for every service, and no later changes.
  if (auto* health = server_->GetHealthCheckService()) health->Shutdown();
  for (const auto& hook : drain_hooks_) {
    try {
      hook();
    } catch (const std::exception& e) {
      spdlog::error("drain hook failed: {}", e.what());
    }
  }
  server_->Shutdown(std::chrono::system_clock::now() + timeout);
  server_->Wait();
  SLAMCAST_HAPPENS_AFTER(&detail::calls_done_key);
  {
    std::lock_guard lock(mutex_);
    state_ = State::kStopped;
  }
  changed_.notify_all();
  spdlog::info("server on {} stopped", address_);
}

void ServerRunner::wait() {
  std::unique_lock lock(mutex_);
  changed_.wait(lock, [&] { return state_ == State::kStopped; });
}

int ServerRunner::run_until_signal() {
  struct sigaction action {};
  action.sa_handler = record_signal;
  sigemptyset(&action.sa_mask);
  struct sigaction old_int {}, old_term {};
  g_signal.store(0);
  sigaction(SIGINT, &action, &old_int);
  sigaction(SIGTERM, &action, &old_term);
  int signo = 0;
  {
    std::unique_lock lock(mutex_);
    while (state_ == State::kServing && (signo = g_signal.load()) == 0) {
      changed_.wait_for(lock, std::chrono::milliseconds(50));
    }
  }
  // A second Ctrl-C during the drain ends the process the usual way.
  sigaction(SIGINT, &old_int, nullptr);
  sigaction(SIGTERM, &old_term, nullptr);
  if (signo != 0) spdlog::info("signal {} received", signo);
  shutdown();
  return signo;
}

}  // namespace slamcast::rpc
