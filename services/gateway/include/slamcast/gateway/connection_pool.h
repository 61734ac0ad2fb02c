#pragma once
// Connections from the gateway to one backend replica. gRPC multiplexes every stream of a channel
// over one HTTP/2 connection, and relaying many busy streams over a single connection costs the
// gateway and the backend about three times the CPU per message (benchmarks/gateway, 64
// viewers). So each relayed stream leases the least busy of several connections, each carrying
// at most `streams_per_connection` streams at a time; a new connection is opened when all are
// that busy, up to `max_connections` (beyond it, streams share the least busy ones).

#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <grpcpp/channel.h>

#include "slamcast/rpc/client.h"

namespace slamcast::gateway {

class ConnectionPool {
 public:
  struct Options {
    // Makes the connections (settings and TLS, files read once; shared by the pools of one
    // backend service). Its options need own_connection; null: plaintext, rpc's defaults.
    std::shared_ptr<const rpc::ChannelMaker> channels;
    int streams_per_connection = 4;
    int max_connections = 256;
  };

  // Throws Error(kInvalidArgument) when options.channels does not make own connections.
  ConnectionPool(std::string address, Options options);

  // A channel on its own connection, leased for one stream: the lease ends when the last copy of
  // the returned pointer is gone.
  std::shared_ptr<grpc::Channel> lease();

  // Connections opened so far, and streams leased now.
  size_t connections() const;
  int leased() const;

 private:
  struct Connection {
    std::shared_ptr<grpc::Channel> channel;
    std::atomic<int> streams{0};
  };

  const std::string address_;
  Options options_;
  mutable std::mutex mutex_;
  std::vector<std::shared_ptr<Connection>> connections_;
};

}  // namespace slamcast::gateway
