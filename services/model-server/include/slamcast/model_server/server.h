#pragma once
// A complete model server: the Ingest, Explore and Admin services on one gRPC server (health,
// reflection, keepalive, drain on SIGTERM via rpc::ServerRunner), the /metrics endpoint, the
// scenes (recovered from the data directory at construction) and a ticker for peer poses,
// session expiry, gauges and snapshots. slamcast-model-server's main is this class; tests run
// it in-process.

#include <memory>
#include <string>

#include "slamcast/model_server/config.h"
#include "slamcast/model_server/scene_registry.h"
#include "slamcast/rpc/metrics.h"

namespace slamcast::model_server {

class ModelServer {
 public:
  // Recovers the scenes of config.data_dir; Error(kDataLoss) when stored data is unreadable.
  explicit ModelServer(ServerConfig config);
  // Shuts down (without drain time) if still running, then makes every log durable.
  ~ModelServer();
  ModelServer(const ModelServer&) = delete;
  ModelServer& operator=(const ModelServer&) = delete;

  // Binds and serves; prints "listening on HOST:PORT" and "metrics on HOST:PORT" (announce).
  void start();
  int port() const;
  // 0 without a metrics endpoint.
  int metrics_port() const;
  // Graceful drain (streams end with UNAVAILABLE so clients reconnect elsewhere), then stop.
  void shutdown();
  // Serves until SIGTERM/SIGINT, then drains; returns the signal number.
  int run_until_signal();

  const ServerConfig& config() const;
  SceneRegistry& scenes();
  rpc::Metrics& metrics();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace slamcast::model_server
