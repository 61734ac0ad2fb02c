#include "slamcast/rpc/cli.h"

#include <array>
#include <cctype>
#include <charconv>
#include <cmath>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/client_identity.h"
#include "slamcast/rpc/tls.h"

namespace slamcast::rpc {
namespace {

constexpr std::array<std::string_view, 7> kLogLevels = {"trace", "debug", "info", "warn", "error", "critical", "off"};

void assign_env_names(CLI::App& app) {
  const CLI::Option* help = app.get_help_ptr();
  const CLI::Option* help_all = app.get_help_all_ptr();
  for (CLI::Option* option : app.get_options()) {
    if (option == help || option == help_all || !option->get_envname().empty()) continue;
    const auto& long_names = option->get_lnames();
    if (long_names.empty()) continue;
    option->envname(CommandLine::env_name("--" + long_names.front()));
  }
  for (CLI::App* sub : app.get_subcommands([](CLI::App*) { return true; })) assign_env_names(*sub);
}

}  // namespace

CommandLine::CommandLine(std::string program, std::string description) : app_(std::move(description), std::move(program)) {
  app_.set_help_flag("-h,--help", "Print this help and exit");
  app_.get_formatter()->column_width(36);
}

void ClientTlsFlags::add_to(CLI::App& app, const std::string& prefix, const std::string& servers) {
  app.add_flag(prefix + "-tls", enabled, "Connect to the " + servers + " with TLS");
  app.add_option(prefix + "-tls-ca", ca_file,
                 "PEM roots that sign the " + servers + "' certificates (implies " + prefix +
                     "-tls; default: the system's roots)");
  app.add_option(prefix + "-tls-server-name", server_name,
                 "Name checked against the " + servers + "' certificates instead of their addresses");
  app.add_option(prefix + "-tls-cert", cert_file,
                 "PEM certificate chain presented to the " + servers + " (mutual TLS, for servers started with "
                     "--tls-client-ca; implies " + prefix + "-tls; with " + prefix + "-tls-key)");
  app.add_option(prefix + "-tls-key", key_file, "PEM private key of " + prefix + "-tls-cert");
}

void ClientTlsFlags::validate(const std::string& prefix) const {
  const auto bad = [](const std::string& what) { throw Error(ErrorCode::kInvalidArgument, what); };
  if (cert_file.empty() != key_file.empty()) {
    bad(prefix + "-tls-cert and " + prefix + "-tls-key go together (the client certificate and its key)");
  }
  if (!server_name.empty() && !used()) {
    bad(prefix + "-tls-server-name needs " + prefix + "-tls, " + prefix + "-tls-ca or " + prefix + "-tls-cert");
  }
}

void ClientTlsFlags::apply_to(ChannelOptions& options, const std::string& prefix) const {
  validate(prefix);
  options.tls = used();
  options.tls_ca_file = ca_file;
  options.tls_server_name = server_name;
  options.tls_cert_file = cert_file;
  options.tls_key_file = key_file;
  // The channel maker reads them too, but its errors do not name the flags.
  if (!ca_file.empty()) read_pem_certificates(ca_file, prefix + "-tls-ca");
  if (!cert_file.empty()) read_pem_key_pair(cert_file, prefix + "-tls-cert", key_file, prefix + "-tls-key");
}

std::string CommandLine::env_name(std::string_view long_flag) {
  while (!long_flag.empty() && long_flag.front() == '-') long_flag.remove_prefix(1);
  std::string name = "SLAMCAST_";
  for (char c : long_flag) {
    name += c == '-' ? '_' : static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  }
  return name;
}

void CommandLine::add_server_flags(ServerFlags& flags) {
  ServerOptions& server = flags.server;
  app_.add_option("--listen", server.listen, "HOST:PORT of the gRPC server (port 0: any free port)")
      ->capture_default_str();
  app_.add_option("--metrics-listen", flags.metrics_listen,
                  "HOST:PORT of the Prometheus /metrics endpoint (port 0: any free port; empty: none)")
      ->capture_default_str();
  app_.add_option("--tls-cert", server.tls_cert_file, "PEM certificate chain; with --tls-key the server speaks TLS")
      ->check(CLI::ExistingFile);
  app_.add_option("--tls-key", server.tls_key_file, "PEM private key of --tls-cert")->check(CLI::ExistingFile);
  app_.add_option("--tls-client-ca", server.tls_client_ca_file,
                  "PEM roots of client certificates (mutual TLS, needs --tls-cert): only clients presenting a "
                  "certificate they signed get through; empty: no client certificate asked for")
      ->check(CLI::Validator(
          [](std::string& path) -> std::string {
            try {
              read_pem_certificates(path, "");
              return {};
            } catch (const Error& e) {
              return e.what();  // CLI11 puts the flag's name before it
            }
          },
          "FILE"));
  add_duration_option("--tls-reload-interval", server.tls_reload_interval,
                      "How often the TLS files (--tls-*, and a service's certificates for its backends) are re-read "
                      "for rotated certificates: new connections use them once they pass the start checks, broken "
                      "ones are logged and ignored; 0: read once");
  app_.add_option("--tls-client-allow", server.tls_client_allow,
                  "Client identities admitted (needs --tls-client-ca; repeatable or comma-separated): "
                  "[pkg.Service[/Method]=]PATTERN, PATTERN = dns:NAME, uri:URI, cn:NAME or NAME, '*' a wildcard; "
                  "other clients get PERMISSION_DENIED (health checks: only rules scoped to grpc.health.v1.Health)")
      ->delimiter(',')
      ->check(CLI::Validator(
          [](std::string& rule) -> std::string { return ClientAllowList::rule_error(rule).value_or(""); }, "RULE"));
  add_duration_option("--drain-timeout", server.drain_timeout,
                      "On SIGTERM/SIGINT: how long running calls may take to finish");
  app_.add_option("--max-message-bytes", server.max_message_bytes, "Largest gRPC message received or sent")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  add_log_level_flag(flags.log_level);
}

void CommandLine::add_log_level_flag(std::string& level) {
  app_.add_option("--log-level", level, "Log level: trace, debug, info, warn, error, critical, off")
      ->check(CLI::IsMember(std::vector<std::string>(kLogLevels.begin(), kLogLevels.end())))
      ->capture_default_str();
  log_level_ = &level;
}

CLI::Option* CommandLine::add_duration_option(const std::string& name, std::chrono::milliseconds& value,
                                              const std::string& description) {
  CLI::Option* option = app_.add_option_function<std::string>(
      name, [&value](const std::string& text) { value = parse_duration(text); },
      description + " (e.g. 250ms, 30s, 10m, 2h)");
  option->check(CLI::Validator(
      [](std::string& text) -> std::string {
        try {
          parse_duration(text);
          return {};
        } catch (const Error& e) {
          return e.what();
        }
      },
      "DURATION"));
  option->default_str(format_duration(value));
  return option;
}

std::optional<int> CommandLine::parse(int argc, const char* const* argv) {
  assign_env_names(app_);
  try {
    app_.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app_.exit(e);
  }
  if (log_level_ != nullptr) configure_logging(*log_level_);
  return std::nullopt;
}

int run_main(const std::function<int()>& body) {
  try {
    return body();
  } catch (const Error& e) {
    spdlog::critical("{} ({})", e.what(), to_string(e.code()));
  } catch (const std::exception& e) {
    spdlog::critical("{}", e.what());
  }
  return 1;
}

void configure_logging(std::string_view level) {
  bool known = false;
  for (std::string_view name : kLogLevels) known = known || name == level;
  if (!known) throw Error(ErrorCode::kInvalidArgument, "unknown log level '" + std::string(level) + "'");
  auto logger = spdlog::get("slamcast");
  if (!logger) logger = spdlog::stderr_color_mt("slamcast");
  logger->set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%^%l%$] %v");
  spdlog::set_default_logger(logger);
  spdlog::set_level(spdlog::level::from_str(std::string(level)));
}

std::chrono::milliseconds parse_duration(std::string_view text) {
  const auto fail = [&]() -> std::chrono::milliseconds {
    throw Error(ErrorCode::kInvalidArgument,
                "'" + std::string(text) + "' is not a duration (e.g. 250ms, 30s, 10m, 2h, 7d; plain numbers are seconds)");
  };
  double value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || ec != std::errc() || !std::isfinite(value) || value < 0) return fail();
  const std::string_view unit(end, static_cast<size_t>(text.data() + text.size() - end));
  double ms_per_unit = 0;
  if (unit.empty() || unit == "s") {
    ms_per_unit = 1e3;
  } else if (unit == "ms") {
    ms_per_unit = 1;
  } else if (unit == "m") {
    ms_per_unit = 60e3;
  } else if (unit == "h") {
    ms_per_unit = 3600e3;
  } else if (unit == "d") {
    ms_per_unit = 86400e3;
  } else {
    return fail();
  }
  const double ms = value * ms_per_unit;
  if (ms > 1e15) return fail();  // ~30000 years: a typo, not a duration
  return std::chrono::milliseconds(std::llround(ms));
}

std::string format_duration(std::chrono::milliseconds duration) {
  const long long ms = duration.count();
  struct Unit {
    long long ms;
    const char* suffix;
  };
  for (const Unit unit : {Unit{86400000, "d"}, Unit{3600000, "h"}, Unit{60000, "m"}, Unit{1000, "s"}}) {
    if (ms != 0 && ms % unit.ms == 0) return std::to_string(ms / unit.ms) + unit.suffix;
  }
  return std::to_string(ms) + "ms";
}

}  // namespace slamcast::rpc
