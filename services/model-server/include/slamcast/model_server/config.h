#pragma once
// Settings of a model server; flags and environment variables as in docs/services.md.

#include <chrono>
#include <cstdint>
#include <string>

#include "slamcast/codec/block_batch.h"
#include "slamcast/rpc/cli.h"

namespace slamcast::model_server {

struct ServerConfig {
  rpc::ServerFlags flags = default_flags();
  // Empty: in memory only.
  std::string data_dir;
  std::chrono::milliseconds session_ttl{std::chrono::minutes(10)};
  // 0 = no periodic snapshots (the log then only grows).
  std::chrono::milliseconds snapshot_interval{std::chrono::minutes(5)};
  uint32_t max_request_blocks = 4096;
  codec::CodecId codec = codec::CodecId::kMcCompact;
  // true: every MC block version is encoded once and shared; false: the paper's way, each
  // batch compressed per request (mc-zstd, whole batch).
  bool compress_once = true;
  // Conversion, persistence and per-request compression threads; 0 = one per core.
  size_t worker_threads = 0;
  // Outbound queue of each viewer call.
  size_t stream_queue_messages = 64;
  // Non-empty: every Ingest call needs a bearer token of role ingest for its scene (or "*"),
  // signed with the secret in this file (slamcast-token mints them); empty: Ingest is open.
  std::string ingest_token_secret_file;
  size_t stream_queue_bytes = 4 << 20;

  static rpc::ServerFlags default_flags();
};

// Adds the model server's flags (common server flags included) bound to `config`.
void add_flags(rpc::CommandLine& cli, ServerConfig& config);

}  // namespace slamcast::model_server
