#pragma once
// Settings of a reconstruction service; flags and environment variables as in docs/services.md.

#include <chrono>
#include <cstdint>
#include <functional>
#include <string>

#include "slamcast/codec/block_batch.h"
#include "slamcast/rpc/cli.h"

namespace slamcast::reconstruction {

struct SessionReport;

struct ReconstructionConfig {
  rpc::ServerFlags flags = default_flags();
  // Model-server replicas (rpc::parse_backend_spec syntax); each scene goes to the replica the
  // consistent-hash ring gives it, the same one the gateway picks for its viewers.
  std::string model_server = "127.0.0.1:50052";
  std::chrono::milliseconds resolve_interval{std::chrono::seconds(10)};
  // The Ingest connections to the model servers: TLS (--model-server-tls...), and a file holding
  // the bearer token sent on every call (the role a gateway would check).
  rpc::ClientTlsFlags model_server_tls;
  std::string model_server_token_file;
  // "auto" (CUDA when a GPU is present, else the CPU backend), "cpu" or "cuda".
  std::string device = "auto";
  // How the fusion threads wait for their GPU: auto, spin, yield or block (CudaWait in
  // slamcast/core/device.h); many sessions per GPU, each with a thread, want fewer spinning cores.
  std::string cuda_wait = "auto";
  // Defaults of a capture session (a hello may choose its own).
  float voxel_size = 0.005f;
  // 0 = kDefaultTruncationVoxels voxel sizes.
  float truncation = 0.0f;
  // Largest TSDF package to the model server, and packages per second and session (0 = no
  // limit). The flush at the end of a capture is not rate-limited.
  uint32_t package_blocks = 512;
  double package_rate = 100.0;
  codec::CodecId codec = codec::CodecId::kTsdfShuffleZstd;
  int zstd_level = 1;
  // Concurrent capture sessions of this process (sessions still delivering their last blocks
  // count too).
  uint32_t max_sessions = 64;
  // Frames accepted while fusion is busy with an earlier one (1 or 2); more are dropped.
  uint32_t frame_queue = 1;
  // Voxel blocks of a session's active pool (6 KiB each; device memory on CUDA).
  uint32_t pool_blocks = 1u << 17;
  // GPU memory a CUDA device keeps free of sessions (for the CUDA context, buffers of others).
  uint64_t gpu_reserve_bytes = uint64_t{1} << 30;
  // Payload bytes a session keeps for resending until the model server acknowledges them;
  // while more are outstanding, no new packages are taken out of the stream set.
  uint64_t max_unacked_bytes = uint64_t{64} << 20;
  // How long a hello waits for the model server's welcome before the capture is accepted
  // anyway (the session then connects in the background and keeps its packages meanwhile).
  std::chrono::milliseconds welcome_timeout{std::chrono::seconds(2)};
  // Reconnection to the model server.
  std::chrono::milliseconds reconnect_initial{std::chrono::milliseconds(100)};
  std::chrono::milliseconds reconnect_max{std::chrono::seconds(5)};
  // Optional: called once per session when it has delivered everything (or gave up), with its
  // figures; tests and benchmarks read the final model here. Runs on the session's thread.
  std::function<void(const SessionReport&)> on_session_done;
  // Copy every block of the final model into SessionReport::blocks (for on_session_done).
  bool report_blocks = false;

  static constexpr float kDefaultTruncationVoxels = 6.0f;
  static constexpr float kMinVoxelSize = 0.002f;
  static constexpr float kMaxVoxelSize = 0.05f;

  static rpc::ServerFlags default_flags();
  // Throws Error(kInvalidArgument) naming the first bad setting.
  void validate() const;
};

// Adds the service's flags (common server flags included) bound to `config`.
void add_flags(rpc::CommandLine& cli, ReconstructionConfig& config);

}  // namespace slamcast::reconstruction
