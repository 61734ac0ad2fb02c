#pragma once
// Client side: channels with optional TLS (and a client certificate for servers that require
// one: mutual TLS), keepalive, reconnect backoff and a bearer token sent
// on every call; and an exponential backoff for the application's own retries (re-opening a
// stream after the connection broke).

#include <chrono>
#include <cstdint>
#include <memory>
#include <random>
#include <string>
#include <string_view>

#include <grpcpp/channel.h>
#include <grpcpp/client_context.h>
#include <grpcpp/security/credentials.h>

namespace slamcast::rpc {

struct ChannelOptions {
  // HOST:PORT, or any gRPC target ("dns:///name:port", "ipv4:10.0.0.1:50051,10.0.0.2:50051").
  std::string target;
  // TLS with the roots of tls_ca_file (PEM), or the system's roots when it is empty.
  bool tls = false;
  std::string tls_ca_file;
  // Name checked against the server certificate instead of the target's host (tests, IPs).
  std::string tls_server_name;
  // The client's own PEM certificate chain and private key, presented in the handshake (mutual
  // TLS); both or neither, and only with tls.
  std::string tls_cert_file;
  std::string tls_key_file;
  // How often tls_ca_file, tls_cert_file and tls_key_file are re-read (certificate rotation):
  // new connections use new files once they pass the checks of rpc/tls.h; broken versions are
  // logged and ignored. 0 = read once. Files are watched once per process (rpc/tls.h).
  std::chrono::milliseconds tls_reload_interval{std::chrono::seconds(60)};
  // Sent as "authorization: Bearer <token>" on every call when not empty.
  std::string bearer_token;
  int max_message_bytes = 64 << 20;
  // A connection of this channel's own instead of the one gRPC shares between channels with
  // the same target and arguments (load tests that stand in for many clients).
  bool own_connection = false;
  // Client keepalive pings (servers allow one per 5 s by default; do not go below).
  std::chrono::milliseconds keepalive_time{std::chrono::seconds(20)};
  std::chrono::milliseconds keepalive_timeout{std::chrono::seconds(10)};
  // gRPC's own reconnection of a broken connection: the wait before the first new attempt,
  // growing up to the maximum.
  std::chrono::milliseconds initial_reconnect_backoff{std::chrono::milliseconds(200)};
  std::chrono::milliseconds max_reconnect_backoff{std::chrono::seconds(5)};
  // How long one connection attempt (TCP, TLS and HTTP/2 handshakes) may take before it counts
  // as failed. Must stay above a slow link's handshake time, or no connection ever comes up.
  std::chrono::milliseconds connect_timeout{std::chrono::seconds(20)};
};

// Throws Error(kInvalidArgument) for an empty target, inconsistent TLS options, or TLS files
// that are unreadable or hold no PEM certificate / key (rpc/tls.h).
std::shared_ptr<grpc::Channel> make_channel(const ChannelOptions& options);

// make_channel for many channels of the same settings (a pool of connections): the TLS files
// are checked by the constructor, which throws what make_channel throws (an empty
// options.target is allowed here), and then read once or re-read (tls_reload_interval).
class ChannelMaker {
 public:
  explicit ChannelMaker(ChannelOptions options);
  // A channel to `target`; options.target is not used.
  std::shared_ptr<grpc::Channel> make(const std::string& target) const;
  const ChannelOptions& options() const { return options_; }

 private:
  ChannelOptions options_;
  std::shared_ptr<grpc::ChannelCredentials> credentials_;
};

// Waits until the channel is connected; false when the deadline passed first.
bool wait_connected(grpc::Channel& channel, std::chrono::milliseconds timeout);

// Per-call alternative to ChannelOptions::bearer_token.
void add_bearer_token(grpc::ClientContext& context, std::string_view token);

// Delays before successive attempts: initial, initial * multiplier, ... up to max, each spread
// by +- jitter (a fraction) so that many clients do not retry in lockstep.
class Backoff {
 public:
  struct Options {
    std::chrono::milliseconds initial{100};
    std::chrono::milliseconds max{std::chrono::seconds(10)};
    double multiplier = 2.0;
    double jitter = 0.2;
  };

  explicit Backoff(Options options, uint64_t seed = std::random_device{}());
  Backoff() : Backoff(Options{}) {}

  // The delay to wait before the next attempt.
  std::chrono::milliseconds next();
  // After a success: the next delay is `initial` again.
  void reset() { attempt_ = 0; }
  int attempts() const { return attempt_; }

 private:
  Options options_;
  int attempt_ = 0;
  std::mt19937_64 random_;
};

}  // namespace slamcast::rpc
