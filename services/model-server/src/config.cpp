#include "slamcast/model_server/config.h"


namespace slamcast::model_server {

rpc::ServerFlags ServerConfig::default_flags() {
  rpc::ServerFlags flags;
  flags.server.listen = "0.0.0.0:50052";
  flags.metrics_listen = "0.0.0.0:9102";
  return flags;
}

void add_flags(rpc::CommandLine& cli, ServerConfig& config) {
  cli.add_server_flags(config.flags);
  CLI::App& app = cli.app();
  // Not --data-dir: its variable SLAMCAST_DATA_DIR names the test data, and a server started by
  // a test or benchmark would keep its scenes there and recover them in the next run.
  app.add_option("--model-data-dir", config.data_dir,
                 "Directory of the scenes' append-only block logs and snapshots; empty: in memory only")
      ->capture_default_str();
  cli.add_duration_option("--session-ttl", config.session_ttl,
                          "How long a disconnected session keeps its stream set for resumption");
  cli.add_duration_option("--snapshot-interval", config.snapshot_interval,
                          "How often each changed scene is snapshotted and its log truncated; 0: never");
  app.add_option("--max-request-blocks", config.max_request_blocks,
                 "Largest BlockRequest.max_blocks served; larger requests get RESOURCE_EXHAUSTED")
      ->check(CLI::Range(1u, 65536u))
      ->capture_default_str();
  app.add_option_function<std::string>(
         "--codec",
         [&config](const std::string& name) {
           config.codec = name == "mc-zstd" ? codec::CodecId::kMcZstd : codec::CodecId::kMcCompact;
         },
         "Default codec of MC batches to viewers: compact (mc-compact) or mc-zstd")
      ->check(CLI::IsMember({"compact", "mc-zstd"}))
      ->default_str(config.codec == codec::CodecId::kMcZstd ? "mc-zstd" : "compact");
  app.add_option("--compress-once", config.compress_once,
                 "true: encode each MC block version once and share it; false: compress every batch per "
                 "request (the paper's way, mc-zstd)")
      ->default_str(config.compress_once ? "true" : "false");
  app.add_option("--ingest-token-secret-file", config.ingest_token_secret_file,
                 "File with the token secret that signs ingest tokens; set, every Ingest call needs "
                 "'authorization: Bearer <token>' of role ingest for its scene; empty: Ingest is open")
      ->capture_default_str();
  app.add_option("--worker-threads", config.worker_threads,
                 "Worker threads for conversion, persistence and per-request compression; 0: one per core (at least 2)")
      ->capture_default_str();
}

}  // namespace slamcast::model_server
