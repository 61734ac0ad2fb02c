#include "slamcast/reconstruction/config.h"

#include <cmath>

#include "slamcast/core/error.h"

namespace slamcast::reconstruction {

rpc::ServerFlags ReconstructionConfig::default_flags() {
  rpc::ServerFlags flags;
  flags.server.listen = "0.0.0.0:50053";
  flags.metrics_listen = "0.0.0.0:9103";
  return flags;
}

void ReconstructionConfig::validate() const {
  auto bad = [](const std::string& what) { throw Error(ErrorCode::kInvalidArgument, what); };
  if (device != "auto" && device != "cpu" && device != "cuda") bad("--device must be auto, cpu or cuda");
  if (cuda_wait != "auto" && cuda_wait != "spin" && cuda_wait != "yield" && cuda_wait != "block") {
    bad("--cuda-wait must be auto, spin, yield or block");
  }
  if (!(voxel_size >= kMinVoxelSize && voxel_size <= kMaxVoxelSize)) {
    bad("--voxel-size must be in [" + std::to_string(kMinVoxelSize) + ", " + std::to_string(kMaxVoxelSize) + "] metres");
  }
  if (!std::isfinite(truncation) || truncation < 0) bad("--truncation must be >= 0 metres");
  if (package_blocks == 0 || package_blocks > 65536) bad("--package-blocks must be in [1, 65536]");
  if (!std::isfinite(package_rate) || package_rate < 0) bad("--package-rate must be >= 0");
  if (codec::voxel_kind(codec) != codec::VoxelKind::kTsdf) bad("--codec must be a TSDF codec");
  if (max_sessions == 0) bad("--max-sessions must be >= 1");
  if (frame_queue == 0 || frame_queue > 8) bad("--frame-queue must be in [1, 8]");
  if (pool_blocks < 1024) bad("--pool-blocks must be >= 1024");
  if (max_unacked_bytes == 0) bad("--max-unacked-bytes must be > 0");
  if (model_server.empty()) bad("--model-server is required");
  model_server_tls.validate("--model-server");
}

void add_flags(rpc::CommandLine& cli, ReconstructionConfig& config) {
  cli.add_server_flags(config.flags);
  CLI::App& app = cli.app();
  app.add_option("--model-server", config.model_server,
                 "Model-server replicas for Ingest: HOST:PORT[,HOST:PORT...] or dns:///NAME:PORT; each scene goes to "
                 "the replica the consistent-hash ring gives it (the gateway's choice for its viewers)")
      ->capture_default_str();
  cli.add_duration_option("--resolve-interval", config.resolve_interval, "How often dns:/// names are resolved again");
  config.model_server_tls.add_to(app, "--model-server", "model servers");
  app.add_option("--model-server-token-file", config.model_server_token_file,
                 "File holding the bearer token sent to the model servers (slamcast-token)");
  app.add_option("--device,--backend", config.device,
                 "Fusion backend of new sessions: auto (CUDA on the least-loaded GPU when one is present, else the "
                 "CPU), cpu or cuda")
      ->check(CLI::IsMember({"auto", "cpu", "cuda"}))
      ->capture_default_str();
  app.add_option("--cuda-wait", config.cuda_wait,
                 "How the fusion threads wait for their GPU: auto (the driver's choice), spin (lowest latency, a "
                 "core each), yield (spins but gives its core away) or block (sleeps; least CPU with many sessions)")
      ->check(CLI::IsMember({"auto", "spin", "yield", "block"}))
      ->capture_default_str();
  app.add_option("--voxel-size", config.voxel_size,
                 "Voxel size of a capture session whose hello asks for none, metres (0.002 to 0.05)")
      ->capture_default_str();
  app.add_option("--truncation", config.truncation,
                 "TSDF truncation distance of a session whose hello asks for none, metres; 0: 6 voxel sizes")
      ->capture_default_str();
  app.add_option("--package-blocks", config.package_blocks, "Most TSDF blocks per package to the model server")
      ->check(CLI::Range(1u, 65536u))
      ->capture_default_str();
  app.add_option("--package-rate", config.package_rate,
                 "Packages per second and session while capturing, at most (0: no limit; the final flush is "
                 "never limited)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option_function<std::string>(
         "--codec", [&config](const std::string& name) { config.codec = codec::codec_from_name(name); },
         "Codec of the packages: tsdf-shuffle-zstd (byte planes + zstd, lossless) or tsdf-zstd (the paper's)")
      ->check(CLI::IsMember({"tsdf-shuffle-zstd", "tsdf-zstd"}))
      ->default_str(std::string(codec::codec_name(config.codec)));
  app.add_option("--zstd-level", config.zstd_level, "zstd level of the packages")
      ->check(CLI::Range(1, 19))
      ->capture_default_str();
  app.add_option("--max-sessions", config.max_sessions,
                 "Concurrent capture sessions of this process (also those still delivering their last blocks)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--frame-queue", config.frame_queue,
                 "Frames accepted while fusion is busy with an earlier one; frames beyond are dropped and counted")
      ->check(CLI::Range(1u, 8u))
      ->capture_default_str();
  app.add_option("--pool-blocks", config.pool_blocks,
                 "Voxel blocks of a session's active pool, 6 KiB each (GPU memory on CUDA); blocks beyond swap to "
                 "host memory")
      ->check(CLI::Range(1024u, 1u << 24))
      ->capture_default_str();
  app.add_option("--gpu-reserve-bytes", config.gpu_reserve_bytes,
                 "GPU memory of each device that sessions leave free")
      ->capture_default_str();
  app.add_option("--max-unacked-bytes", config.max_unacked_bytes,
                 "Package bytes a session keeps for resending until the model server acknowledges them; beyond, "
                 "blocks wait in the stream set")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
}

}  // namespace slamcast::reconstruction
