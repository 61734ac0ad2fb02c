#include <gtest/gtest.h>

#include <cstdlib>
#include <string>
#include <vector>

#include "slamcast/core/error.h"
#include "slamcast/rpc/address.h"
#include "slamcast/rpc/cli.h"

namespace slamcast::rpc {
namespace {

using namespace std::chrono_literals;

// Sets environment variables for one test and removes them afterwards.
class ScopedEnv {
 public:
  ~ScopedEnv() {
    for (const auto& name : names_) unsetenv(name.c_str());
  }
  void set(const std::string& name, const std::string& value) {
    setenv(name.c_str(), value.c_str(), 1);
    names_.push_back(name);
  }

 private:
  std::vector<std::string> names_;
};

std::optional<int> parse(CommandLine& cli, std::vector<std::string> args) {
  std::vector<const char*> argv{"prog"};
  for (const auto& a : args) argv.push_back(a.c_str());
  return cli.parse(static_cast<int>(argv.size()), argv.data());
}

TEST(Cli, EnvNames) {
  EXPECT_EQ(CommandLine::env_name("--listen"), "SLAMCAST_LISTEN");
  EXPECT_EQ(CommandLine::env_name("--metrics-listen"), "SLAMCAST_METRICS_LISTEN");
  EXPECT_EQ(CommandLine::env_name("token-secret-file"), "SLAMCAST_TOKEN_SECRET_FILE");
}

TEST(Cli, DefaultsWhenNothingIsGiven) {
  CommandLine cli("prog", "test");
  ServerFlags flags;
  flags.server.listen = "127.0.0.1:50052";
  cli.add_server_flags(flags);
  EXPECT_FALSE(parse(cli, {}).has_value());
  EXPECT_EQ(flags.server.listen, "127.0.0.1:50052");
  EXPECT_EQ(flags.log_level, "info");
  EXPECT_EQ(flags.server.drain_timeout, 10s);
}

TEST(Cli, EveryFlagAlsoComesFromTheEnvironment) {
  ScopedEnv env;
  env.set("SLAMCAST_LISTEN", "127.0.0.1:7001");
  env.set("SLAMCAST_METRICS_LISTEN", "127.0.0.1:7002");
  env.set("SLAMCAST_LOG_LEVEL", "warn");
  env.set("SLAMCAST_DRAIN_TIMEOUT", "1500ms");
  env.set("SLAMCAST_MAX_MESSAGE_BYTES", "1234567");
  env.set("SLAMCAST_DATA_DIR", "/tmp/scenes");
  env.set("SLAMCAST_COMPRESS_ONCE", "false");
  CommandLine cli("prog", "test");
  ServerFlags flags;
  cli.add_server_flags(flags);
  std::string data_dir;
  bool compress_once = true;
  cli.app().add_option("--data-dir", data_dir, "program-specific option");
  cli.app().add_flag("--compress-once,!--no-compress-once", compress_once, "a boolean flag");
  ASSERT_FALSE(parse(cli, {}).has_value());
  EXPECT_EQ(flags.server.listen, "127.0.0.1:7001");
  EXPECT_EQ(flags.metrics_listen, "127.0.0.1:7002");
  EXPECT_EQ(flags.log_level, "warn");
  EXPECT_EQ(flags.server.drain_timeout, 1500ms);
  EXPECT_EQ(flags.server.max_message_bytes, 1234567);
  EXPECT_EQ(data_dir, "/tmp/scenes");
  EXPECT_FALSE(compress_once);
  configure_logging("info");
}

TEST(Cli, TheCommandLineWinsOverTheEnvironment) {
  ScopedEnv env;
  env.set("SLAMCAST_LISTEN", "127.0.0.1:7001");
  CommandLine cli("prog", "test");
  ServerFlags flags;
  cli.add_server_flags(flags);
  ASSERT_FALSE(parse(cli, {"--listen", "127.0.0.1:7999"}).has_value());
  EXPECT_EQ(flags.server.listen, "127.0.0.1:7999");
}

TEST(Cli, HelpListsEveryFlagWithItsVariable) {
  CommandLine cli("slamcast-test", "A test program.");
  ServerFlags flags;
  cli.add_server_flags(flags);
  std::string data_dir;
  cli.app().add_option("--data-dir", data_dir, "Scene directory");
  testing::internal::CaptureStdout();
  const auto code = parse(cli, {"--help"});
  const std::string help = testing::internal::GetCapturedStdout();
  ASSERT_TRUE(code.has_value());
  EXPECT_EQ(*code, 0);
  for (const char* text : {"--listen", "SLAMCAST_LISTEN", "--metrics-listen", "SLAMCAST_METRICS_LISTEN", "--log-level",
                           "SLAMCAST_LOG_LEVEL", "--tls-cert", "SLAMCAST_TLS_CERT", "--tls-key", "SLAMCAST_TLS_KEY",
                           "--tls-client-ca", "SLAMCAST_TLS_CLIENT_CA",
                           "--drain-timeout", "SLAMCAST_DRAIN_TIMEOUT", "--max-message-bytes",
                           "SLAMCAST_MAX_MESSAGE_BYTES", "--data-dir", "SLAMCAST_DATA_DIR", "A test program."}) {
    EXPECT_NE(help.find(text), std::string::npos) << text << " missing from:\n" << help;
  }
  EXPECT_EQ(help.find("SLAMCAST_HELP"), std::string::npos);
  EXPECT_NE(help.find("0.0.0.0:50051"), std::string::npos) << "defaults are shown";
}

TEST(Cli, UsageErrorsReturnANonzeroCode) {
  for (const std::vector<std::string>& args : std::vector<std::vector<std::string>>{
           {"--log-level", "loud"}, {"--drain-timeout", "soon"}, {"--no-such-flag"}, {"--tls-cert", "/no/such/file"},
           {"--tls-client-ca", "/no/such/ca.pem"}, {"--tls-client-ca", "/etc/hostname"},
           {"--max-message-bytes", "-5"}}) {
    CommandLine cli("prog", "test");
    ServerFlags flags;
    cli.add_server_flags(flags);
    testing::internal::CaptureStderr();
    const auto code = parse(cli, args);
    const std::string err = testing::internal::GetCapturedStderr();
    ASSERT_TRUE(code.has_value()) << args[0];
    EXPECT_NE(*code, 0) << args[0];
    EXPECT_FALSE(err.empty()) << args[0];
  }
}

TEST(Cli, BadEnvironmentValuesAreUsageErrors) {
  ScopedEnv env;
  env.set("SLAMCAST_LOG_LEVEL", "chatty");
  CommandLine cli("prog", "test");
  ServerFlags flags;
  cli.add_server_flags(flags);
  testing::internal::CaptureStderr();
  const auto code = parse(cli, {});
  testing::internal::GetCapturedStderr();
  ASSERT_TRUE(code.has_value());
  EXPECT_NE(*code, 0);
}

TEST(Cli, Durations) {
  EXPECT_EQ(parse_duration("250ms"), 250ms);
  EXPECT_EQ(parse_duration("30s"), 30s);
  EXPECT_EQ(parse_duration("30"), 30s);
  EXPECT_EQ(parse_duration("1.5"), 1500ms);
  EXPECT_EQ(parse_duration("10m"), 10min);
  EXPECT_EQ(parse_duration("2h"), 2h);
  EXPECT_EQ(parse_duration("7d"), 168h);
  EXPECT_EQ(parse_duration("0"), 0ms);
  for (const char* bad : {"", "s", "-1s", "5x", "1e30d", "nan", "inf", "10 s"}) {
    EXPECT_THROW(parse_duration(bad), Error) << bad;
  }
  EXPECT_EQ(format_duration(600s), "10m");
  EXPECT_EQ(format_duration(1500ms), "1500ms");
  EXPECT_EQ(format_duration(2h), "2h");
  EXPECT_EQ(format_duration(0ms), "0ms");
  EXPECT_EQ(parse_duration(format_duration(86400s)), 86400s);
}

TEST(Cli, LogLevels) {
  EXPECT_NO_THROW(configure_logging("debug"));
  EXPECT_THROW(configure_logging("verbose"), Error);
  configure_logging("info");
}

TEST(Cli, RunMainTurnsErrorsIntoExitCodes) {
  EXPECT_EQ(run_main([] { return 3; }), 3);
  EXPECT_EQ(run_main([]() -> int { throw Error(ErrorCode::kInvalidArgument, "bad flag"); }), 1);
  EXPECT_EQ(run_main([]() -> int { throw std::runtime_error("boom"); }), 1);
}

TEST(Address, ParseAndFormat) {
  const HostPort a = parse_host_port("127.0.0.1:50051");
  EXPECT_EQ(a.host, "127.0.0.1");
  EXPECT_EQ(a.port, 50051);
  const HostPort b = parse_host_port("[::1]:0");
  EXPECT_EQ(b.host, "::1");
  EXPECT_EQ(b.port, 0);
  EXPECT_EQ(parse_host_port("model-server:50052").host, "model-server");
  EXPECT_EQ(format_host_port("::", 9), "[::]:9");
  EXPECT_EQ(format_host_port("0.0.0.0", 9101), "0.0.0.0:9101");
  for (const char* bad : {"", "localhost", ":50051", "host:", "host:65536", "host:-1", "host:12ab", "::1:50051", "[]:5"}) {
    EXPECT_THROW(parse_host_port(bad), Error) << bad;
  }
}

}  // namespace
}  // namespace slamcast::rpc
