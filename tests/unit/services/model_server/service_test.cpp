// The server as an operator sees it: Prometheus metrics, health, the command line of the
// binary (every flag of docs/services.md with its environment variable) and the drain on SIGTERM.

#include <gtest/gtest.h>

#include <signal.h>

#include <fstream>
#include <regex>
#include <sstream>

#include "grpc/health/v1/health.grpc.pb.h"
#include "support.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

std::string scrape(int port) {
  const auto response = http_get("127.0.0.1", port, "/metrics");
  EXPECT_EQ(response.status, 200);
  return response.body;
}

// Every sample line of the text format: name{labels} value.
void expect_parses(const std::string& text) {
  const std::regex sample(R"(^[a-zA-Z_:][a-zA-Z0-9_:]*(\{([a-zA-Z_][a-zA-Z0-9_]*="[^"]*",?)*\})? ([-+]?[0-9.]+([eE][-+]?[0-9]+)?|[-+]?Inf|NaN|Nan)$)");
  std::istringstream lines(text);
  std::string line;
  size_t samples = 0;
  while (std::getline(lines, line)) {
    if (line.empty() || line[0] == '#') continue;
    EXPECT_TRUE(std::regex_match(line, sample)) << line;
    ++samples;
  }
  EXPECT_GT(samples, 10u);
}

TEST(ServiceTest, PrometheusScrapeParsesAndByteCountersGrow) {
  auto config = test_config();
  config.flags.metrics_listen = "127.0.0.1:0";
  model_server::ModelServer server(config);
  server.start();
  ASSERT_GT(server.metrics_port(), 0);
  auto channel = channel_to(server.port());
  const TsdfMap model = make_model(31);
  auto source = ingest(channel, "metered", record_batches(model, 100));
  auto viewer = std::make_shared<Viewer>();
  viewer->open(channel, "metered");
  ASSERT_TRUE(viewer->welcome());
  ASSERT_TRUE(viewer->request(50));

  const std::string out = R"(slamcast_model_server_bytes_total)";
  const std::string labels = R"(direction="out",rpc="explore",scene="metered")";
  const std::string first = scrape(server.metrics_port());
  expect_parses(first);
  const auto sent_before = prometheus_value(first, out, labels);
  ASSERT_TRUE(sent_before);
  EXPECT_GT(*sent_before, 0);
  EXPECT_GT(prometheus_value(first, out, R"(direction="in",rpc="ingest",scene="metered")").value_or(0), 0);
  EXPECT_GT(prometheus_value(first, out, R"(direction="in",rpc="explore",scene="metered")").value_or(0), 0);
  EXPECT_GT(prometheus_value(first, out, R"(direction="out",rpc="ingest",scene="metered")").value_or(0), 0);
  EXPECT_EQ(prometheus_value(first, "slamcast_model_server_blocks_sent_total").value_or(0), 50);
  EXPECT_EQ(prometheus_value(first, "slamcast_model_server_active_sessions", R"(scene="metered")").value_or(0), 1);
  EXPECT_EQ(prometheus_value(first, "slamcast_model_server_model_blocks", R"(scene="metered")").value_or(0),
            convert_model(model).size());
  EXPECT_EQ(prometheus_value(first, "slamcast_model_server_scenes").value_or(0), 1);
  EXPECT_GT(prometheus_value(first, "slamcast_model_server_request_latency_seconds_count").value_or(0), 0);
  EXPECT_GT(prometheus_value(first, "slamcast_model_server_ingest_lag_seconds_count").value_or(0), 0);
  // The set gauge is refreshed once a second.
  EXPECT_TRUE(eventually([&] {
    return prometheus_value(scrape(server.metrics_port()), "slamcast_model_server_stream_set_blocks").value_or(0) ==
           static_cast<double>(convert_model(model).size() - 50);
  }));

  ASSERT_TRUE(viewer->sync());
  const std::string second = scrape(server.metrics_port());
  expect_parses(second);
  EXPECT_GT(prometheus_value(second, out, labels).value_or(0), *sent_before);
  EXPECT_EQ(prometheus_value(second, "slamcast_model_server_blocks_sent_total").value_or(0), convert_model(model).size());
  viewer->cancel();
  viewer->wait();
  EXPECT_TRUE(eventually([&] {
    return prometheus_value(scrape(server.metrics_port()), "slamcast_model_server_active_sessions", R"(scene="metered")") == 0;
  }));
}

TEST(ServiceTest, HealthReportsEveryService) {
  model_server::ModelServer server(test_config());
  server.start();
  auto channel = channel_to(server.port());
  auto stub = grpc::health::v1::Health::NewStub(channel);
  for (const char* service : {"", "slamcast.v1.Ingest", "slamcast.v1.Explore", "slamcast.v1.Admin"}) {
    grpc::ClientContext context;
    grpc::health::v1::HealthCheckRequest request;
    request.set_service(service);
    grpc::health::v1::HealthCheckResponse response;
    ASSERT_TRUE(stub->Check(&context, request, &response).ok()) << service;
    EXPECT_EQ(response.status(), grpc::health::v1::HealthCheckResponse::SERVING) << service;
  }
}

// The model server's rows of docs/services.md (its own table and the common flags).
std::vector<std::pair<std::string, std::string>> documented_flags() {
  std::ifstream in(std::string(SLAMCAST_SOURCE_DIR) + "/docs/services.md");
  std::string line, section;
  std::vector<std::pair<std::string, std::string>> flags;
  const std::regex row(R"(^\| `(--[a-z-]+)[^`]*`(, `(--[a-z-]+)[^`]*`)? \| `(SLAMCAST_[A-Z_]+)`(, `(SLAMCAST_[A-Z_]+)`)? \|)");
  while (std::getline(in, line)) {
    if (line.rfind("## ", 0) == 0) section = line;
    if (section != "## Common flags (all three servers)" && section != "## `slamcast-model-server`") continue;
    std::smatch m;
    if (!std::regex_search(line, m, row)) continue;
    flags.emplace_back(m[1], m[4]);
    if (m[3].matched) flags.emplace_back(m[3], m[6]);
  }
  return flags;
}

TEST(ServiceTest, HelpListsEveryDocumentedFlagWithItsVariable) {
  const auto flags = documented_flags();
  ASSERT_GE(flags.size(), 12u);
  const auto help = run_command({SLAMCAST_MODEL_SERVER_BINARY, "--help"});
  EXPECT_EQ(help.exit_code, 0);
  for (const auto& [flag, env] : flags) {
    const std::regex entry("\\n\\s+" + flag + "[ =][^\\n]*\\(Env:" + env + "\\)");
    EXPECT_TRUE(std::regex_search(help.out, entry)) << flag << " / " << env << " missing in:\n" << help.out;
  }
  // A bad value is a usage error, not a crash.
  EXPECT_NE(run_command({SLAMCAST_MODEL_SERVER_BINARY, "--codec", "gzip"}).exit_code, 0);
  EXPECT_NE(run_command({SLAMCAST_MODEL_SERVER_BINARY, "--max-request-blocks", "0"}).exit_code, 0);
}

TEST(ServiceTest, EnvironmentConfiguresAndSigtermDrains) {
  TempDir dir;
  Subprocess server({SLAMCAST_MODEL_SERVER_BINARY, "--log-level", "warn"},
                    {"SLAMCAST_LISTEN=127.0.0.1:0", "SLAMCAST_METRICS_LISTEN=127.0.0.1:0",
                     "SLAMCAST_MAX_REQUEST_BLOCKS=77", "SLAMCAST_MODEL_DATA_DIR=" + dir.path(), "SLAMCAST_DRAIN_TIMEOUT=2s"});
  const auto metrics = server.wait_for_line("metrics on ");
  const auto address = server.wait_for_line("listening on ");
  ASSERT_TRUE(metrics && address);
  auto channel = channel_to(std::stoi(address->substr(address->rfind(':') + 1)));
  auto source = ingest(channel, "drain", record_batches(make_model(32), 300));
  auto viewer = std::make_shared<Viewer>();
  viewer->open(channel, "drain");
  const auto welcome = viewer->welcome();
  ASSERT_TRUE(welcome);
  EXPECT_EQ(welcome->limits().max_blocks_per_request(), 77u);
  server.signal(SIGTERM);
  // Open calls end with UNAVAILABLE so that clients move to another replica.
  EXPECT_EQ(viewer->wait().error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(source->wait().error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(server.wait(), 0);
}

}  // namespace
}  // namespace slamcast::test
