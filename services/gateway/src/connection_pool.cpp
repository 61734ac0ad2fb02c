#include "slamcast/gateway/connection_pool.h"

#include <algorithm>

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/channel_arguments.h>

namespace slamcast::gateway {
namespace {

int ms(std::chrono::milliseconds d) { return static_cast<int>(d.count()); }

// The settings of rpc::make_channel, plus an argument that differs per connection: channels with
// equal arguments would share one connection (gRPC's global subchannel pool).
std::shared_ptr<grpc::Channel> open_connection(const std::string& address, const rpc::ChannelOptions& options) {
  static std::atomic<int> next_connection{0};
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(options.max_message_bytes);
  args.SetMaxSendMessageSize(options.max_message_bytes);
  args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, ms(options.keepalive_time));
  args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, ms(options.keepalive_timeout));
  args.SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, ms(options.initial_reconnect_backoff));
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, ms(options.min_reconnect_backoff));
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, ms(options.max_reconnect_backoff));
  args.SetInt("slamcast.gateway.connection", next_connection++);
  return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
}

}  // namespace

ConnectionPool::ConnectionPool(std::string address, Options options)
    : address_(std::move(address)), options_(std::move(options)) {}

std::shared_ptr<grpc::Channel> ConnectionPool::lease() {
  std::shared_ptr<Connection> chosen;
  {
    std::lock_guard lock(mutex_);
    for (const auto& connection : connections_) {
      if (!chosen || connection->streams.load() < chosen->streams.load()) chosen = connection;
    }
    const bool all_busy = !chosen || chosen->streams.load() >= std::max(1, options_.streams_per_connection);
    if (all_busy && static_cast<int>(connections_.size()) < std::max(1, options_.max_connections)) {
      chosen = std::make_shared<Connection>();
      chosen->channel = open_connection(address_, options_.channel);
      connections_.push_back(chosen);
    }
    ++chosen->streams;
  }
  // The returned pointer shares ownership with a lease that gives the slot back.
  struct Lease {
    std::shared_ptr<Connection> connection;
    ~Lease() { --connection->streams; }
  };
  std::shared_ptr<Lease> lease(new Lease{std::move(chosen)});
  grpc::Channel* channel = lease->connection->channel.get();
  return std::shared_ptr<grpc::Channel>(std::move(lease), channel);
}

size_t ConnectionPool::connections() const {
  std::lock_guard lock(mutex_);
  return connections_.size();
}

int ConnectionPool::leased() const {
  std::lock_guard lock(mutex_);
  int n = 0;
  for (const auto& connection : connections_) n += connection->streams.load();
  return n;
}

}  // namespace slamcast::gateway
