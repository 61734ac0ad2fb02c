// The slamcast-gateway and slamcast-healthcheck binaries as deployments run them: flags and
// environment, announcements, /metrics, SIGTERM, SIGKILL mid-stream with the viewer resuming
// through another gateway replica.

#include <gtest/gtest.h>

#include <csignal>
#include <thread>

#include "fixture.h"
#include "test_backend.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

using namespace std::chrono_literals;
using grpc::StatusCode;
using rpc::Role;

const std::string kGateway = SLAMCAST_GATEWAY_BIN;
const std::string kHealthcheck = SLAMCAST_HEALTHCHECK_BIN;

// Runs a command through the shell with stderr folded into stdout.
CommandResult run_shell(const std::string& command) { return run_command({"/bin/sh", "-c", command + " 2>&1"}); }

class GatewayProcess {
 public:
  GatewayProcess(const std::string& secret_file, std::vector<std::string> args, std::vector<std::string> env = {})
      : process_(command(secret_file, std::move(args)), env) {
    // The two announcements, in either order.
    std::string metrics;
    while (address_.empty() || metrics.empty()) {
      const auto line = process_.read_line();
      if (!line) throw std::runtime_error("gateway did not start: " + process_.output());
      if (line->rfind("listening on ", 0) == 0) address_ = line->substr(13);
      if (line->rfind("metrics on ", 0) == 0) metrics = line->substr(11);
    }
    metrics_port_ = std::stoi(metrics.substr(metrics.rfind(':') + 1));
  }

  const std::string& address() const { return address_; }
  int metrics_port() const { return metrics_port_; }
  Subprocess& process() { return process_; }

 private:
  static std::vector<std::string> command(const std::string& secret_file, std::vector<std::string> args) {
    std::vector<std::string> argv = {kGateway, "--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0",
                                     "--log-level", "warn"};
    if (!secret_file.empty()) {
      argv.push_back("--token-secret-file");
      argv.push_back(secret_file);
    }
    argv.insert(argv.end(), args.begin(), args.end());
    return argv;
  }

  Subprocess process_;
  std::string address_;
  int metrics_port_ = 0;
};

class GatewayProcessTest : public testing::Test {
 protected:
  std::string secret_file() { return dir_.write("secret", test_secret().bytes() + "\n"); }
  TempDir dir_;
};

TEST_F(GatewayProcessTest, HelpNamesEveryFlagOfTheContract) {
  const CommandResult help = run_command({kGateway, "--help"});
  EXPECT_EQ(help.exit_code, 0);
  for (const char* flag : {"--listen", "--metrics-listen", "--log-level", "--drain-timeout", "--tls-cert", "--tls-key",
                           "--tls-client-ca", "--tls-reload-interval", "--tls-client-allow",
                           "--model-server", "--reconstruction", "--resolve-interval", "--token-secret-file",
                           "--max-message-bytes", "--max-requests-per-second", "SLAMCAST_MODEL_SERVER",
                           "SLAMCAST_RESOLVE_INTERVAL", "SLAMCAST_MAX_REQUESTS_PER_SECOND", "50051", "9101"}) {
    EXPECT_NE(help.out.find(flag), std::string::npos) << flag;
  }
}

TEST_F(GatewayProcessTest, RefusesToRunWithoutATokenSecret) {
  const CommandResult result = run_shell(kGateway + " --listen 127.0.0.1:0 --metrics-listen ''");
  EXPECT_EQ(result.exit_code, 1);
  EXPECT_NE(result.out.find("--token-secret-file is required"), std::string::npos) << result.out;
  const CommandResult short_secret =
      run_shell(kGateway + " --listen 127.0.0.1:0 --metrics-listen '' --token-secret-file " +
                dir_.write("short", "tooshort"));
  EXPECT_EQ(short_secret.exit_code, 1);
}

TEST_F(GatewayProcessTest, ConfiguredFromTheEnvironmentServesMetricsAndDrainsOnSigterm) {
  TestBackend backend(200);
  GatewayProcess gateway("", {}, {"SLAMCAST_TOKEN_SECRET_FILE=" + secret_file(),
                                  "SLAMCAST_MODEL_SERVER=" + backend.address(), "SLAMCAST_RECONSTRUCTION=",
                                  "SLAMCAST_MAX_REQUESTS_PER_SECOND=1000", "SLAMCAST_DRAIN_TIMEOUT=5s"});
  Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
  ASSERT_TRUE(viewer.join("lab").has_value());
  ASSERT_TRUE(viewer.request(50).has_value());

  // The relay counts a message once its send has been queued, which may be a moment after the
  // viewer already read it: scrape until the batch is counted.
  HttpResponse metrics;
  const auto downstream = [&] {
    return prometheus_value(metrics.body, "slamcast_gateway_relayed_bytes_total",
                            "direction=\"downstream\",service=\"explore\"")
        .value_or(0);
  };
  EXPECT_TRUE(eventually([&] {
    metrics = http_get("127.0.0.1", gateway.metrics_port(), "/metrics");
    return downstream() > 50 * 64;
  }, 5s)) << "downstream bytes " << downstream();
  ASSERT_EQ(metrics.status, 200);
  EXPECT_EQ(prometheus_value(metrics.body, "slamcast_gateway_active_streams", "service=\"explore\""), 1);
  EXPECT_EQ(prometheus_value(metrics.body, "slamcast_gateway_auth_failures_total", "reason=\"expired\""), 0);
  EXPECT_EQ(prometheus_value(metrics.body, "slamcast_gateway_backend_errors_total", "service=\"capture\""), 0);

  gateway.process().signal(SIGTERM);
  EXPECT_FALSE(viewer.read().has_value());
  EXPECT_EQ(viewer.finish().error_code(), StatusCode::UNAVAILABLE);
  EXPECT_EQ(gateway.process().wait(10s), 0);
}

TEST_F(GatewayProcessTest, ViewerResumesThroughAnotherGatewayAfterAKill) {
  std::vector<std::unique_ptr<TestBackend>> backends;
  std::string list;
  for (int i = 0; i < 3; ++i) {
    backends.push_back(std::make_unique<TestBackend>(1000));
    list += (i ? "," : "") + backends.back()->address();
  }
  const std::string secret = secret_file();
  auto first = std::make_unique<GatewayProcess>(secret, std::vector<std::string>{"--model-server", list});
  GatewayProcess second(secret, {"--model-server", list});
  const std::string scene = "lab";
  const std::string bearer = token(scene, Role::kExplore);

  std::string received;
  std::string session_id;
  {
    Viewer viewer(channel_to(first->address()), bearer);
    const auto welcome = viewer.join(scene);
    ASSERT_TRUE(welcome.has_value());
    EXPECT_FALSE(welcome->resumed());
    session_id = welcome->session_id();
    for (int r = 0; r < 3; ++r) {
      const auto batch = viewer.request(100);
      ASSERT_TRUE(batch.has_value());
      received += batch->blocks().payload();
    }
    first->process().signal(SIGKILL);  // mid-stream: the call is open
    EXPECT_EQ(first->process().wait(5s), 128 + SIGKILL);
    EXPECT_FALSE(viewer.request(100).has_value());
    EXPECT_EQ(viewer.finish().error_code(), StatusCode::UNAVAILABLE);
  }
  first.reset();
  // The backend notices that the first relay is gone.
  EXPECT_TRUE(eventually([&] {
    int cancelled = 0;
    for (const auto& b : backends) cancelled += b->stats.cancelled.load();
    return cancelled == 1;
  }));

  Viewer viewer(channel_to(second.address()), bearer);
  const auto welcome = viewer.join(scene, session_id);
  if (!welcome) {
    const grpc::Status status = viewer.finish();
    FAIL() << "no welcome: " << status.error_code() << " " << status.error_message();
  }
  EXPECT_TRUE(welcome->resumed()) << "the second gateway routes the scene to the replica holding the session";
  EXPECT_EQ(welcome->session_id(), session_id);
  EXPECT_EQ(welcome->pending_blocks(), 700u);
  bool complete = false;
  while (!complete) {
    const auto batch = viewer.request(128);
    ASSERT_TRUE(batch.has_value());
    received += batch->blocks().payload();
    complete = batch->complete();
  }
  EXPECT_TRUE(viewer.finish().ok());
  std::string expected;
  for (uint64_t i = 0; i < 1000; ++i) expected += block_bytes(scene, i);
  EXPECT_TRUE(received == expected) << "the resumed model differs from the backend's";
  int resumed = 0;
  for (const auto& b : backends) resumed += b->stats.resumed.load();
  EXPECT_EQ(resumed, 1);
}

// ---------------------------------------------------------------------------------------------
// slamcast-healthcheck

TEST(Healthcheck, ServingNotServingUnknownAndUnreachable) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address(), ""));
  const std::string address = " --address " + gateway.address();

  CommandResult r = run_shell(kHealthcheck + address);
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("SERVING"), std::string::npos) << r.out;
  r = run_shell(kHealthcheck + address + " --service slamcast.v1.Explore");
  EXPECT_EQ(r.exit_code, 0) << r.out;
  r = run_shell(kHealthcheck + address + " --service slamcast.v1.Capture");  // no reconstruction replicas
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.out.find("NOT_SERVING"), std::string::npos) << r.out;
  r = run_shell(kHealthcheck + address + " --service no.such.Service");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.out.find("does not know this service"), std::string::npos) << r.out;

  int closed_port;
  {
    TestBackend gone;
    closed_port = gone.port();
  }
  r = run_shell(kHealthcheck + " --address 127.0.0.1:" + std::to_string(closed_port) + " --timeout 300ms");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.out.find("no answer within"), std::string::npos) << r.out;
  r = run_shell(kHealthcheck);
  EXPECT_NE(r.exit_code, 0) << "--address is required";
}

TEST(Healthcheck, DrainingServerIsNotServing) {
  TestBackend backend;
  rpc::ServerOptions server;
  server.drain_timeout = 3s;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address(), backend.address()), server);
  Camera camera(channel_to(gateway.address()), token("lab", Role::kCapture));  // keeps the drain going
  camera.hello("lab");
  ASSERT_TRUE(camera.read().has_value());
  std::thread drain([&] { gateway.server().shutdown(); });
  std::this_thread::sleep_for(300ms);
  const CommandResult r = run_shell(kHealthcheck + " --address " + gateway.address() + " --timeout 1s");
  EXPECT_EQ(r.exit_code, 1) << r.out;
  camera.finish();
  drain.join();
}

TEST(Healthcheck, Tls) {
  const Certificate cert = make_self_signed_certificate();
  TempDir dir;
  TestBackend backend;
  rpc::ServerOptions server;
  server.tls_cert_file = dir.write("cert.pem", cert.cert_pem);
  server.tls_key_file = dir.write("key.pem", cert.key_pem);
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()), server);
  const std::string ca = dir.write("ca.pem", cert.cert_pem);
  CommandResult r =
      run_shell(kHealthcheck + " --address " + gateway.address() + " --tls --tls-ca " + ca + " --tls-server-name localhost");
  EXPECT_EQ(r.exit_code, 0) << r.out;
  r = run_shell(kHealthcheck + " --address " + gateway.address() + " --timeout 500ms");
  EXPECT_EQ(r.exit_code, 1) << "plaintext against TLS: " << r.out;
}

// A probe of a server that requires client certificates presents one of the client CA.
TEST(Healthcheck, MutualTls) {
  TempDir dir;
  const CertificateAuthority ca("internal CA");
  const Certificate server_certificate = ca.issue("localhost");
  const Certificate probe_certificate = ca.issue("kubelet-probe");
  const CertificateAuthority other("another CA");
  const Certificate stranger = other.issue("stranger");
  TestBackend backend;
  rpc::ServerOptions server;
  server.tls_cert_file = dir.write("cert.pem", server_certificate.cert_pem);
  server.tls_key_file = dir.write("key.pem", server_certificate.key_pem);
  server.tls_client_ca_file = dir.write("client-ca.pem", ca.cert_pem());
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()), server);
  const std::string tls = kHealthcheck + " --address " + gateway.address() + " --timeout 1s --tls --tls-ca " +
                          dir.write("ca.pem", ca.cert_pem()) + " --tls-server-name localhost";
  const std::string probe = " --tls-cert " + dir.write("probe.pem", probe_certificate.cert_pem) + " --tls-key " +
                            dir.write("probe.key", probe_certificate.key_pem);

  CommandResult r = run_shell(tls + probe);
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("SERVING"), std::string::npos) << r.out;
  r = run_shell(tls);
  EXPECT_EQ(r.exit_code, 1) << "no client certificate: " << r.out;
  r = run_shell(tls + " --tls-cert " + dir.write("stranger.pem", stranger.cert_pem) + " --tls-key " +
                dir.write("stranger.key", stranger.key_pem));
  EXPECT_EQ(r.exit_code, 1) << "a certificate of another CA: " << r.out;
  r = run_shell(tls + " --tls-cert " + dir.write("only.pem", probe_certificate.cert_pem));
  EXPECT_NE(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("--tls-cert and --tls-key go together"), std::string::npos) << r.out;
  r = run_shell(tls + " --tls-cert " + dir.path() + "/missing.pem --tls-key " + dir.path() + "/probe.key");
  EXPECT_NE(r.exit_code, 0) << "a missing certificate file: " << r.out;
}

// --tls-client-allow leaves health checks out of its unscoped rules: a probe needs a certificate
// of the client CA, not a listed identity; a rule scoped to grpc.health.v1.Health limits probes.
TEST(Healthcheck, ClientAllowListAndProbes) {
  TempDir dir;
  const CertificateAuthority ca("internal CA");
  const Certificate server_certificate = ca.issue("localhost");
  const Certificate probe_certificate = ca.issue("kubelet-probe");
  TestBackend backend;
  rpc::ServerOptions server;
  server.tls_cert_file = dir.write("cert.pem", server_certificate.cert_pem);
  server.tls_key_file = dir.write("key.pem", server_certificate.key_pem);
  server.tls_client_ca_file = dir.write("client-ca.pem", ca.cert_pem());
  const std::string probe = " --timeout 1s --tls --tls-ca " + dir.write("ca.pem", ca.cert_pem()) +
                            " --tls-server-name localhost --tls-cert " +
                            dir.write("probe.pem", probe_certificate.cert_pem) + " --tls-key " +
                            dir.write("probe.key", probe_certificate.key_pem);
  {
    server.tls_client_allow = {"cn:gateway-*"};
    GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()), server);
    const CommandResult r = run_shell(kHealthcheck + " --address " + gateway.address() + probe);
    EXPECT_EQ(r.exit_code, 0) << r.out;
    EXPECT_NE(r.out.find("SERVING"), std::string::npos) << r.out;
  }
  server.tls_client_allow = {"cn:gateway-*", "grpc.health.v1.Health=cn:monitoring"};
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()), server);
  const CommandResult r = run_shell(kHealthcheck + " --address " + gateway.address() + probe);
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_NE(r.out.find("(code 7): the client certificate (CN=kubelet-probe, DNS:localhost) may not call "
                       "/grpc.health.v1.Health/Check"),
            std::string::npos)
      << r.out;
}

}  // namespace
}  // namespace slamcast::test
