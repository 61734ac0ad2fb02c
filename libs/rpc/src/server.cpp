#include "slamcast/rpc/server.h"

#include <atomic>
#include <csignal>
#include <iostream>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/address.h"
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

}  // namespace

ServerRunner::ServerRunner(ServerOptions options) : options_(std::move(options)) {}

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
  if (options_.max_message_bytes <= 0) throw Error(ErrorCode::kInvalidArgument, "max message bytes must be > 0");

  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::InsecureServerCredentials();
  if (!options_.tls_cert_file.empty()) {
    PemKeyPair own = read_pem_key_pair(options_.tls_cert_file, "--tls-cert", options_.tls_key_file, "--tls-key");
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({std::move(own.private_key), std::move(own.certificate_chain)});
    if (!options_.tls_client_ca_file.empty()) {
      ssl.pem_root_certs = read_pem_certificates(options_.tls_client_ca_file, "--tls-client-ca");
      ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
    }
    credentials = grpc::SslServerCredentials(ssl);
  }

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
  for (const auto& configure : configure_) configure(builder);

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
  const char* security = options_.tls_cert_file.empty()         ? "plaintext"
                         : options_.tls_client_ca_file.empty() ? "TLS"
                                                               : "TLS, client certificates required";
  spdlog::info("gRPC server on {} ({})", address_, security);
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
