#pragma once
// A complete reconstruction service: slamcast.v1.Capture on one gRPC server (health,
// reflection, keepalive, drain via rpc::ServerRunner) and /metrics. Each capture session gets
// its own fusion pipeline, placed on the least-loaded GPU (placement.h) or on the CPU backend,
// and its own Ingest uplink to the model server that owns the scene. slamcast-reconstruction's
// main is this class; tests and benchmarks run it in-process.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "slamcast/fusion/pipeline.h"
#include "slamcast/reconstruction/config.h"
#include "slamcast/rpc/metrics.h"

namespace slamcast::reconstruction {

// What a capture session did, reported when it has delivered everything (or gave up).
struct SessionReport {
  std::string session_id;
  std::string scene_id;
  std::string backend;            // "cpu" or "cuda:N"
  bool complete = false;          // every block reached the model server durably
  std::string error;              // why not, when not complete
  uint64_t frames_received = 0;
  uint64_t frames_fused = 0;
  uint64_t frames_dropped = 0;
  uint64_t frames_rejected = 0;
  uint64_t tracking_lost = 0;
  uint64_t packages_sent = 0;     // sequenced TSDF packages (each once, resends not counted)
  uint64_t blocks_sent = 0;
  uint64_t payload_bytes_sent = 0;  // codec payload bytes of those packages
  uint64_t model_blocks = 0;      // blocks of the final model
  uint64_t reconnects = 0;
  // Seconds from the arrival of the newest frame in a package to its durable ack, per package.
  std::vector<double> ack_latencies;
  // Seconds from a frame's arrival to the end of its integration, per fused frame.
  std::vector<double> frame_latencies;
  // The final model, sorted by key (only with ReconstructionConfig::report_blocks).
  std::vector<fusion::BlockRecord> blocks;
};

class ReconstructionServer {
 public:
  // Throws Error(kInvalidArgument) for bad settings, Error(kUnavailable) for --device cuda
  // without a usable GPU.
  explicit ReconstructionServer(ReconstructionConfig config);
  // Shuts down (without drain time) if still running; sessions still delivering are stopped.
  ~ReconstructionServer();
  ReconstructionServer(const ReconstructionServer&) = delete;
  ReconstructionServer& operator=(const ReconstructionServer&) = delete;

  // Binds and serves; prints "listening on HOST:PORT" and "metrics on HOST:PORT" (announce).
  void start();
  int port() const;
  int metrics_port() const;  // 0 without a metrics endpoint
  // Graceful drain: capture calls may run until the drain deadline, then sessions get the
  // same time again to deliver their last blocks; then everything stops.
  void shutdown();
  int run_until_signal();

  // Sessions that have not finished delivering.
  size_t active_sessions() const;
  // Where sessions run: "cpu" or "cuda" with the GPUs found.
  std::string device_summary() const;

  const ReconstructionConfig& config() const;
  rpc::Metrics& metrics();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace slamcast::reconstruction
