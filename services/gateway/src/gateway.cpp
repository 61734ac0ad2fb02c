#include "slamcast/gateway/gateway.h"

#include <string>
#include <type_traits>
#include <vector>

#include <spdlog/spdlog.h>

#include "admin.h"
#include "relay.h"
#include "slamcast/core/error.h"
#include "slamcast/gateway/backends.h"
#include "slamcast/rpc/scene_id.h"
#include "slamcast/rpc/tls.h"
#include "slamcast/v1/admin.grpc.pb.h"
#include "slamcast/v1/capture.grpc.pb.h"
#include "slamcast/v1/explore.grpc.pb.h"

namespace slamcast::gateway {
namespace {

template <class Request>
Request parse_first(const grpc::ByteBuffer& buffer, const char* type) {
  std::vector<grpc::Slice> slices;
  std::string bytes;
  if (buffer.Dump(&slices).ok()) {
    for (const grpc::Slice& slice : slices) bytes.append(reinterpret_cast<const char*>(slice.begin()), slice.size());
  }
  Request request;
  if (!request.ParseFromString(bytes)) {
    throw Error(ErrorCode::kInvalidArgument, std::string("the first message is not a valid ") + type);
  }
  return request;
}

std::string explore_scene(const grpc::ByteBuffer& first) {
  const auto request = parse_first<v1::ExploreRequest>(first, "ExploreRequest");
  if (!request.has_hello()) throw Error(ErrorCode::kInvalidArgument, "the first message must be an ExploreHello");
  rpc::require_valid_scene_id(request.hello().scene_id());
  return request.hello().scene_id();
}

// GetSceneRequest and ExportSceneRequest both carry the scene id as field 1.
std::string admin_scene(const grpc::ByteBuffer& first) {
  const auto request = parse_first<v1::GetSceneRequest>(first, "Admin request");
  rpc::require_valid_scene_id(request.scene_id());
  return request.scene_id();
}

std::string capture_scene(const grpc::ByteBuffer& first) {
  const auto request = parse_first<v1::CaptureRequest>(first, "CaptureRequest");
  if (!request.has_hello()) throw Error(ErrorCode::kInvalidArgument, "the first message must be a CaptureHello");
  rpc::require_valid_scene_id(request.hello().scene_id());
  return request.hello().scene_id();
}

// Metric label of each rpc::TokenError, in enum order.
constexpr const char* kAuthFailureReasons[] = {"missing",  "malformed",   "bad_signature", "expired",
                                               "not_yet_valid", "wrong_scene", "wrong_role"};
static_assert(std::size(kAuthFailureReasons) == std::extent_v<decltype(RelaySettings::auth_failures)>);

}  // namespace

struct Gateway::Impl {
  // The relaying services: the generated service with its Stream method taking raw bytes, so
  // health and reflection know them by their real names.
  template <class Base>
  class RelayService : public Base {
   public:
    RelayService(Impl* impl, RelayedService* relayed, const char* method)
        : impl_(impl), relayed_(relayed), method_(method) {}
    grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* Stream(grpc::CallbackServerContext* context) override {
      return impl_->open(context, relayed_, method_);
    }

   private:
    Impl* impl_;
    RelayedService* relayed_;
    const char* method_;
  };

  Impl(GatewayOptions options, rpc::Metrics& metrics)
      : options(std::move(options)),
        model_servers("model server", this->options.model_server, this->options.resolve_interval,
                      backend_channel_options(this->options.model_server_tls, "--model-server")),
        reconstructions("reconstruction", this->options.reconstruction, this->options.resolve_interval,
                        backend_channel_options(this->options.reconstruction_tls, "--reconstruction")),
        explore(relayed("explore", rpc::Role::kExplore, &explore_scene, &model_servers, true, metrics)),
        capture(relayed("capture", rpc::Role::kCapture, &capture_scene, &reconstructions, false, metrics)),
        admin(relayed("admin", rpc::Role::kAdmin, &admin_scene, &model_servers, true, metrics)),
        explore_service(this, &explore, kExploreMethod),
        capture_service(this, &capture, kCaptureMethod),
        admin_service(&admin, &settings, &streams) {
    settings.secret = this->options.token_secret;
    settings.max_requests_per_second = this->options.max_requests_per_second;
    settings.queue = this->options.queue;
    auto& failures = metrics.counter_family("slamcast_gateway_auth_failures_total",
                                            "Streams refused for their bearer token, by reason");
    for (size_t i = 0; i < std::size(kAuthFailureReasons); ++i) {
      settings.auth_failures[i] = &failures.Add({{"reason", kAuthFailureReasons[i]}});
    }
  }

  // `service` is the flag prefix of the backend service ("--model-server"), for messages.
  ConnectionPool::Options backend_channel_options(const rpc::ClientTlsFlags& tls, const std::string& service) const {
    rpc::ChannelOptions channel;
    channel.max_message_bytes = options.max_message_bytes;
    // A replica that went away is noticed quickly, and found again soon after it is back.
    channel.max_reconnect_backoff = std::chrono::seconds(2);
    channel.own_connection = true;
    tls.apply_to(channel, service);
    channel.tls_reload_interval = options.tls_reload_interval;
    ConnectionPool::Options connections;
    connections.channels = std::make_shared<const rpc::ChannelMaker>(std::move(channel));
    connections.streams_per_connection = options.streams_per_backend_connection;
    return connections;
  }

  static RelayedService relayed(const char* label, rpc::Role role,
                                std::string (*scene_of_hello)(const grpc::ByteBuffer&), Backends* backends,
                                bool finish_on_drain, rpc::Metrics& metrics) {
    const std::string bytes_name = "slamcast_gateway_relayed_bytes_total";
    const std::string bytes_help = "Message bytes relayed, by service and direction (upstream: client to backend)";
    RelayedService s{label, role, scene_of_hello, backends, finish_on_drain, nullptr, nullptr, nullptr, nullptr};
    s.upstream_bytes = &metrics.counter(bytes_name, bytes_help, {{"service", label}, {"direction", "upstream"}});
    s.downstream_bytes = &metrics.counter(bytes_name, bytes_help, {{"service", label}, {"direction", "downstream"}});
    s.active_streams = &metrics.gauge("slamcast_gateway_active_streams", "Client streams open on this gateway",
                                      {{"service", label}});
    s.backend_errors = &metrics.counter(
        "slamcast_gateway_backend_errors_total",
        "Streams that ended with an error from (or for want of) their backend, not caused by the client",
        {{"service", label}});
    return s;
  }

  grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* open(grpc::CallbackServerContext* context,
                                                                      RelayedService* relayed, const char* method) {
    auto stream = rpc::start_stream<RelayStream>(context, relayed, &settings, std::string(method));
    streams.add(stream);
    stream->check_token();
    return stream.get();
  }

  void set_health(rpc::ServerRunner* server) {
    std::lock_guard lock(health_mutex);
    health_server = server;
    if (server == nullptr) return;
    server->set_serving(v1::Explore::service_full_name(), model_servers.available());
    server->set_serving(v1::Admin::service_full_name(), model_servers.available());
    server->set_serving(v1::Capture::service_full_name(), reconstructions.available());
  }

  GatewayOptions options;
  // The server whose health follows the backends; cleared by the drain, so that no resolver
  // callback reaches a server that is going away. Declared before the backends, whose
  // resolver threads use it until they are joined.
  std::mutex health_mutex;
  rpc::ServerRunner* health_server = nullptr;
  Backends model_servers;
  Backends reconstructions;
  RelaySettings settings;
  RelayedService explore;
  RelayedService capture;
  RelayedService admin;
  rpc::StreamRegistry<RelayStream> streams;
  RelayService<v1::Explore::WithRawCallbackMethod_Stream<v1::Explore::Service>> explore_service;
  RelayService<v1::Capture::WithRawCallbackMethod_Stream<v1::Capture::Service>> capture_service;
  AdminService admin_service;
};

Gateway::Gateway(GatewayOptions options, rpc::Metrics& metrics) {
  if (!options.token_secret) throw Error(ErrorCode::kInvalidArgument, "the gateway needs a token secret");
  if (options.max_requests_per_second < 0) {
    throw Error(ErrorCode::kInvalidArgument, "max requests per second must be >= 0");
  }
  if (options.model_server.empty() && options.reconstruction.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "the gateway needs model-server or reconstruction replicas");
  }
  impl_ = std::make_unique<Impl>(std::move(options), metrics);
}

Gateway::~Gateway() {
  if (!impl_->settings.backend_calls->wait_idle(std::chrono::seconds(10))) {
    spdlog::warn("gateway: {} backend calls still open at shutdown", impl_->settings.backend_calls->count());
  }
}

void Gateway::add_to(rpc::ServerRunner& server) {
  server.add_service(&impl_->explore_service, v1::Explore::service_full_name());
  server.add_service(&impl_->capture_service, v1::Capture::service_full_name());
  server.add_generic_service(&impl_->admin_service);
  server.add_drain_hook([impl = impl_.get()] {
    impl->set_health(nullptr);
    const grpc::Status moving(grpc::StatusCode::UNAVAILABLE, "gateway shutting down; reconnect through another one");
    impl->streams.for_each([&](RelayStream& stream) {
      if (stream.service().finish_on_drain) stream.end(moving);
    });
  });
}

void Gateway::report_health(rpc::ServerRunner& server) {
  impl_->set_health(&server);
  auto follow = [impl = impl_.get()](Backends& backends, std::vector<std::string> services) {
    backends.on_availability([impl, services](bool available) {
      std::lock_guard lock(impl->health_mutex);
      if (impl->health_server == nullptr) return;
      for (const std::string& service : services) impl->health_server->set_serving(service, available);
    });
  };
  follow(impl_->model_servers, {v1::Explore::service_full_name(), v1::Admin::service_full_name()});
  follow(impl_->reconstructions, {v1::Capture::service_full_name()});
  // A resolution that succeeded between set_health() and on_availability() is not missed.
  impl_->set_health(&server);
}

size_t Gateway::open_streams() const { return impl_->streams.open(); }

size_t Gateway::backend_calls() const { return impl_->settings.backend_calls->count(); }

}  // namespace slamcast::gateway
