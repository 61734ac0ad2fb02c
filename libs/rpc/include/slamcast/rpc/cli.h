#pragma once
// Command lines of the slamcast binaries: CLI11, where every long flag --foo-bar can also be set
// through the environment variable SLAMCAST_FOO_BAR (the command line wins), and --help lists
// each flag with its variable. Common server flags: --listen, --metrics-listen, --log-level,
// --tls-cert, --tls-key, --tls-client-ca, --tls-reload-interval, --tls-client-allow,
// --drain-timeout, --max-message-bytes.
//
//   slamcast::rpc::CommandLine cli("slamcast-model-server", "Keeps the models of scenes.");
//   slamcast::rpc::ServerFlags flags;             // defaults may be changed before add_*
//   cli.add_server_flags(flags);
//   cli.app().add_option("--data-dir", data_dir, "Directory of the scenes' logs and snapshots");
//   if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

#include <chrono>
#include <functional>
#include <optional>
#include <string>
#include <string_view>

#include <CLI/CLI.hpp>

#include "slamcast/rpc/client.h"
#include "slamcast/rpc/server.h"

namespace slamcast::rpc {

struct ServerFlags {
  ServerOptions server;
  // HOST:PORT of the Prometheus /metrics endpoint; empty = none.
  std::string metrics_listen = "0.0.0.0:9090";
  // spdlog level: trace, debug, info, warn, error, critical, off.
  std::string log_level = "info";
};

// TLS of one kind of outgoing channel, the flags PREFIX-tls, PREFIX-tls-ca,
// PREFIX-tls-server-name, PREFIX-tls-cert and PREFIX-tls-key (PREFIX e.g. "--model-server").
struct ClientTlsFlags {
  // TLS, implied by any file below, with the roots of ca_file (PEM) or the system's.
  bool enabled = false;
  std::string ca_file;
  // Checked against the servers' certificates instead of their addresses (resolved dns:///
  // replicas are IPs).
  std::string server_name;
  // This side's PEM certificate chain and key, for servers that require client certificates
  // (mutual TLS); both or neither.
  std::string cert_file;
  std::string key_file;

  bool used() const { return enabled || !ca_file.empty() || !cert_file.empty(); }
  // The five flags; `servers` names the other side in their help ("model servers").
  void add_to(CLI::App& app, const std::string& prefix, const std::string& servers);
  // Error(kInvalidArgument), naming the flags, for a certificate without its key or the other
  // way round, and for a server name without TLS.
  void validate(const std::string& prefix) const;
  // validate(), then sets the TLS fields of `options` and reads the files once, for errors that
  // name the flags (unreadable, no PEM certificate, a key that does not match).
  void apply_to(ChannelOptions& options, const std::string& prefix) const;
};

class CommandLine {
 public:
  CommandLine(std::string program, std::string description);

  // Add program-specific options here; they get their environment variable in parse().
  CLI::App& app() { return app_; }

  // --listen, --metrics-listen, --log-level, --tls-cert, --tls-key, --tls-client-ca (a file that
  // is unreadable or holds no PEM certificate is a usage error), --tls-reload-interval,
  // --tls-client-allow (a malformed rule is a usage error), --drain-timeout,
  // --max-message-bytes, defaulting to the values `flags` holds now.
  void add_server_flags(ServerFlags& flags);
  // Only --log-level (for tools and clients).
  void add_log_level_flag(std::string& level);
  // A duration flag: "250ms", "30s", "10m", "2h", "7d", or a plain number of seconds.
  CLI::Option* add_duration_option(const std::string& name, std::chrono::milliseconds& value,
                                   const std::string& description);

  // Parses argv after giving every long option without one its environment variable, then
  // applies the log level (logs go to stderr; stdout is kept for the "listening on" lines).
  // Returns nullopt to go on, or the exit code the program should return: 0 after --help,
  // nonzero after a usage error (its message already printed).
  std::optional<int> parse(int argc, const char* const* argv);

  // "--foo-bar" -> "SLAMCAST_FOO_BAR".
  static std::string env_name(std::string_view long_flag);

 private:
  CLI::App app_;
  std::string* log_level_ = nullptr;
};

// Runs a program's body: a slamcast::Error or other exception escaping it is logged as fatal
// and turns into exit code 1 (libraries never call exit()).
int run_main(const std::function<int()>& body);

// Makes spdlog's default logger write to stderr at the given level; throws
// Error(kInvalidArgument) for an unknown level name.
void configure_logging(std::string_view level);

// "250ms", "30s", "10m", "2h", "7d", or a plain (possibly fractional) number of seconds; throws
// Error(kInvalidArgument) otherwise, and for negative values.
std::chrono::milliseconds parse_duration(std::string_view text);
std::string format_duration(std::chrono::milliseconds duration);

}  // namespace slamcast::rpc
