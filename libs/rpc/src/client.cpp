#include "slamcast/rpc/client.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/security/tls_credentials_options.h>
#include <grpcpp/support/channel_arguments.h>
#include <grpcpp/support/client_interceptor.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/tls.h"

namespace slamcast::rpc {
namespace {

constexpr char kAuthorization[] = "authorization";

class BearerTokenInterceptor : public grpc::experimental::Interceptor {
 public:
  explicit BearerTokenInterceptor(const std::string& header) : header_(header) {}

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(grpc::experimental::InterceptionHookPoints::PRE_SEND_INITIAL_METADATA)) {
      auto* metadata = methods->GetSendInitialMetadata();
      // A token set on the call itself wins.
      if (metadata->find(kAuthorization) == metadata->end()) metadata->emplace(kAuthorization, header_);
    }
    methods->Proceed();
  }

 private:
  const std::string header_;
};

class BearerTokenInterceptorFactory : public grpc::experimental::ClientInterceptorFactoryInterface {
 public:
  explicit BearerTokenInterceptorFactory(std::string_view token) : header_("Bearer " + std::string(token)) {}
  grpc::experimental::Interceptor* CreateClientInterceptor(grpc::experimental::ClientRpcInfo*) override {
    return new BearerTokenInterceptor(header_);
  }

 private:
  std::string header_;
};

int ms(std::chrono::milliseconds d) { return static_cast<int>(d.count()); }

std::shared_ptr<grpc::ChannelCredentials> make_credentials(const ChannelOptions& options) {
  if (options.tls_cert_file.empty() != options.tls_key_file.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "a client certificate needs both its certificate file and its key file");
  }
  if (!options.tls) {
    if (!options.tls_cert_file.empty()) throw Error(ErrorCode::kInvalidArgument, "a client certificate needs TLS");
    return grpc::InsecureChannelCredentials();
  }
  if (options.tls_reload_interval.count() < 0) {
    throw Error(ErrorCode::kInvalidArgument, "a TLS reload interval must not be negative");
  }
  const bool has_files = !options.tls_ca_file.empty() || !options.tls_cert_file.empty();
  if (has_files && options.tls_reload_interval.count() > 0) {
    TlsFiles files;
    files.cert_file = options.tls_cert_file;
    files.key_file = options.tls_key_file;
    files.ca_file = options.tls_ca_file;
    files.cert_setting = "TLS client certificate";
    files.key_setting = "TLS client key";
    const std::shared_ptr<TlsFileWatcher> watcher = TlsFileWatcher::watch(files, options.tls_reload_interval);
    grpc::experimental::TlsChannelCredentialsOptions tls;
    tls.set_certificate_provider(watcher->provider());
    // Roots not watched: gRPC's default (system) roots.
    if (!files.ca_file.empty()) tls.watch_root_certs();
    if (!files.cert_file.empty()) tls.watch_identity_key_cert_pairs();
    return grpc::experimental::TlsCredentials(tls);
  }
  grpc::SslCredentialsOptions ssl;
  if (!options.tls_ca_file.empty()) ssl.pem_root_certs = read_pem_certificates(options.tls_ca_file, "TLS CA file");
  if (!options.tls_cert_file.empty()) {
    PemKeyPair own = read_pem_key_pair(options.tls_cert_file, "TLS client certificate", options.tls_key_file,
                                       "TLS client key");
    ssl.pem_cert_chain = std::move(own.certificate_chain);
    ssl.pem_private_key = std::move(own.private_key);
  }
  return grpc::SslCredentials(ssl);
}

}  // namespace

ChannelMaker::ChannelMaker(ChannelOptions options)
    : options_(std::move(options)), credentials_(make_credentials(options_)) {}

std::shared_ptr<grpc::Channel> ChannelMaker::make(const std::string& target) const {
  if (target.empty()) throw Error(ErrorCode::kInvalidArgument, "no server address given");
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(options_.max_message_bytes);
  args.SetMaxSendMessageSize(options_.max_message_bytes);
  args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, ms(options_.keepalive_time));
  args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, ms(options_.keepalive_timeout));
  args.SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, ms(options_.initial_reconnect_backoff));
  // Despite its name, gRPC's minimum connect timeout: the least time one attempt is given.
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, ms(options_.connect_timeout));
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, ms(options_.max_reconnect_backoff));
  if (options_.own_connection) args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  if (options_.tls && !options_.tls_server_name.empty()) {
    args.SetSslTargetNameOverride(options_.tls_server_name);
  }
  std::vector<std::unique_ptr<grpc::experimental::ClientInterceptorFactoryInterface>> interceptors;
  if (!options_.bearer_token.empty()) {
    interceptors.push_back(std::make_unique<BearerTokenInterceptorFactory>(options_.bearer_token));
  }
  return grpc::experimental::CreateCustomChannelWithInterceptors(target, credentials_, args, std::move(interceptors));
}

std::shared_ptr<grpc::Channel> make_channel(const ChannelOptions& options) {
  if (options.target.empty()) throw Error(ErrorCode::kInvalidArgument, "no server address given");
  return ChannelMaker(options).make(options.target);
}

bool wait_connected(grpc::Channel& channel, std::chrono::milliseconds timeout) {
  return channel.WaitForConnected(std::chrono::system_clock::now() + timeout);
}

void add_bearer_token(grpc::ClientContext& context, std::string_view token) {
  context.AddMetadata(kAuthorization, "Bearer " + std::string(token));
}

Backoff::Backoff(Options options, uint64_t seed) : options_(options), random_(seed) {
  if (options_.initial.count() <= 0 || options_.max < options_.initial || options_.multiplier < 1.0 ||
      options_.jitter < 0.0 || options_.jitter >= 1.0) {
    throw Error(ErrorCode::kInvalidArgument, "backoff needs 0 < initial <= max, multiplier >= 1, 0 <= jitter < 1");
  }
}

std::chrono::milliseconds Backoff::next() {
  const double base = std::min(static_cast<double>(options_.max.count()),
                               static_cast<double>(options_.initial.count()) * std::pow(options_.multiplier, attempt_));
  ++attempt_;
  std::uniform_real_distribution<double> spread(1.0 - options_.jitter, 1.0 + options_.jitter);
  const double delay = std::min(static_cast<double>(options_.max.count()), base * spread(random_));
  return std::chrono::milliseconds(std::max<long long>(1, std::llround(delay)));
}

}  // namespace slamcast::rpc
