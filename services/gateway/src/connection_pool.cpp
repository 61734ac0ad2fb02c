#include "slamcast/gateway/connection_pool.h"

#include <algorithm>

#include "slamcast/core/error.h"

namespace slamcast::gateway {
namespace {

std::shared_ptr<const rpc::ChannelMaker> default_channels() {
  rpc::ChannelOptions options;
  options.own_connection = true;
  return std::make_shared<const rpc::ChannelMaker>(options);
}

}  // namespace

ConnectionPool::ConnectionPool(std::string address, Options options)
    : address_(std::move(address)), options_(std::move(options)) {
  if (!options_.channels) options_.channels = default_channels();
  // Channels with equal settings would otherwise share one connection (gRPC's global pool).
  if (!options_.channels->options().own_connection) {
    throw Error(ErrorCode::kInvalidArgument, "a connection pool needs channels of their own connection");
  }
}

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
      chosen->channel = options_.channels->make(address_);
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
