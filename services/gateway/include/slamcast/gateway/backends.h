#pragma once
// The replicas of one backend service (model servers or reconstruction services) as the gateway
// sees them: a consistent-hash ring over a static list or a dns:/// name (rpc::BackendDirectory,
// the same ring the reconstruction service uses to pick a scene's model server), and a pool of
// connections per replica.
//
// A dns:/// name that does not resolve yet (a Kubernetes headless service before its first pod
// is ready) does not stop the gateway: it keeps trying every resolve interval, and until then
// owner() throws Error(kUnavailable), so clients get UNAVAILABLE and retry.

#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include <grpcpp/channel.h>

#include "slamcast/gateway/connection_pool.h"
#include "slamcast/rpc/routing.h"

namespace slamcast::gateway {

class Backends {
 public:
  // `what` names the service in errors ("model server"). An empty `spec` means none are
  // configured. Throws Error(kInvalidArgument) for a malformed spec.
  Backends(std::string what, std::string_view spec, std::chrono::milliseconds resolve_interval,
           ConnectionPool::Options connections);
  Backends(const Backends&) = delete;
  Backends& operator=(const Backends&) = delete;

  // The replica that owns `scene`; throws Error(kUnavailable) when there is none.
  std::string owner(std::string_view scene) const;
  // Every replica known now; throws Error(kUnavailable) when there is none.
  std::vector<std::string> replicas() const;
  // A channel to one replica, leased for one stream (ConnectionPool::lease).
  std::shared_ptr<grpc::Channel> channel(const std::string& address);
  // Whether some replica is known now.
  bool available() const;
  // Called (from the resolver thread) when available() changes.
  void on_availability(std::function<void(bool)> callback);

 private:
  // The current directory; throws Error(kUnavailable) when there is none.
  std::shared_ptr<rpc::BackendDirectory> directory() const;

  const std::string what_;
  const bool configured_;
  const ConnectionPool::Options connection_options_;
  std::mutex pools_mutex_;
  std::map<std::string, std::shared_ptr<ConnectionPool>> pools_;
  std::mutex callback_mutex_;
  std::function<void(bool)> on_availability_;
  // Last: destroyed first, so that no hook of it runs on the members above once they are gone.
  std::unique_ptr<rpc::RetryingDirectory> directory_;  // null when none are configured
};

}  // namespace slamcast::gateway
