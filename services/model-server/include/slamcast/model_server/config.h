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

  // Handoffs (ingest.proto, step 7): the model-server ring (rpc::parse_backend_spec syntax, the
  // list the gateway and the reconstruction route by; empty: this server neither gives nor
  // takes handoffs), re-read every resolve_interval, and this server's own entry in it (empty:
  // the listen address with the bound port, which needs a --listen host other than 0.0.0.0).
  std::string peers;
  std::chrono::milliseconds resolve_interval{std::chrono::seconds(10)};
  std::string advertise_address;
  // How often the stored scenes are checked for ones this server no longer owns (and soon
  // after the ring changed or an Ingest call ended); failed attempts back off from this up to
  // 16 times it.
  std::chrono::milliseconds handoff_interval{std::chrono::seconds(5)};
  // Handoff bandwidth of this server (0 = no limit), and the blocks of one TsdfBlocks message.
  uint64_t handoff_max_bytes_per_second = 0;
  uint32_t handoff_batch_blocks = 512;
  // An arrival no handoff call continues for this long is given up (the scene is served as it is).
  std::chrono::milliseconds handoff_arrival_timeout{std::chrono::minutes(2)};
  // The handoff calls to the other model servers: TLS (--peer-tls...), and a file with the bearer
  // token sent on every handoff (an ingest token for "*" where the peers check ingest tokens).
  rpc::ClientTlsFlags peer_tls;
  std::string peer_token_file;

  static rpc::ServerFlags default_flags();
  // Throws Error(kInvalidArgument) naming the first bad handoff setting.
  void validate() const;
};

// Adds the model server's flags (common server flags included) bound to `config`.
void add_flags(rpc::CommandLine& cli, ServerConfig& config);

}  // namespace slamcast::model_server
