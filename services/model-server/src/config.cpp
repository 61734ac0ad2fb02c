#include "slamcast/model_server/config.h"

#include "slamcast/core/error.h"
#include "slamcast/rpc/address.h"
#include "slamcast/rpc/routing.h"

namespace slamcast::model_server {

rpc::ServerFlags ServerConfig::default_flags() {
  rpc::ServerFlags flags;
  flags.server.listen = "0.0.0.0:50052";
  flags.metrics_listen = "0.0.0.0:9102";
  return flags;
}

void ServerConfig::validate() const {
  auto bad = [](const std::string& what) { throw Error(ErrorCode::kInvalidArgument, what); };
  if (!peers.empty()) {
    try {
      rpc::parse_backend_spec(peers);
    } catch (const Error& e) {
      bad(std::string("--peers: ") + e.what());
    }
  }
  if (!advertise_address.empty()) {
    try {
      rpc::parse_host_port(advertise_address);
    } catch (const Error& e) {
      bad(std::string("--advertise-address: ") + e.what());
    }
  }
  if (handoff_interval.count() <= 0) bad("--handoff-interval must be > 0");
  if (handoff_batch_blocks == 0 || handoff_batch_blocks > 65536) bad("--handoff-batch-blocks must be in [1, 65536]");
  peer_tls.validate("--peer");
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
  app.add_option("--peers", config.peers,
                 "The model-server ring (HOST:PORT[,HOST:PORT...], dns:///NAME:PORT or file:PATH, the list the gateway "
                 "and the reconstruction use): stored scenes this server no longer owns are handed to their owner; "
                 "empty: no handoffs")
      ->capture_default_str();
  cli.add_duration_option("--resolve-interval", config.resolve_interval,
                          "How often dns:/// names and file: lists of --peers are read again");
  app.add_option("--advertise-address", config.advertise_address,
                 "This server's entry in --peers (e.g. its StatefulSet pod name and port); empty: the --listen "
                 "address with the bound port")
      ->capture_default_str();
  cli.add_duration_option("--handoff-interval", config.handoff_interval,
                          "How often stored scenes are checked for ones owned by another server (also soon after the "
                          "ring changed); failed handoffs back off up to 16 times this");
  app.add_option("--handoff-max-bytes-per-second", config.handoff_max_bytes_per_second,
                 "Bandwidth of the handoffs this server sends; 0: no limit")
      ->capture_default_str();
  app.add_option("--handoff-batch-blocks", config.handoff_batch_blocks, "TSDF blocks per message of a handoff")
      ->check(CLI::Range(1u, 65536u))
      ->capture_default_str();
  cli.add_duration_option("--handoff-arrival-timeout", config.handoff_arrival_timeout,
                          "How long a scene stays arriving (viewers told to retry) after its handoff call broke off, "
                          "before it is served as it is");
  config.peer_tls.add_to(app, "--peer", "other model servers");
  app.add_option("--peer-token-file", config.peer_token_file,
                 "File holding the bearer token sent on handoffs (an ingest token for '*' where the other model "
                 "servers check ingest tokens)");
}

}  // namespace slamcast::model_server
