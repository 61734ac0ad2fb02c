// Certificate rotation without a restart: real files on disk rewritten while a server and its
// clients run (in this process, and a service binary configured through the environment), real
// handshakes on loopback. New connections see the new certificates; broken
// rotated files are refused and the last good credentials stay in use.

#include <gtest/gtest.h>

#include <csignal>
#include <filesystem>
#include <functional>
#include <thread>
#include <tuple>

#include "pipe_service.h"
#include "slamcast/core/error.h"
#include "slamcast/rpc/address.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/metrics.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/tls.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

using namespace std::chrono_literals;

// Short enough for quick tests; gRPC adds up to one second (its refresh of the checked copies).
constexpr auto kReload = 200ms;

bool eventually(const std::function<bool()>& condition, std::chrono::milliseconds timeout = 10s) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (condition()) return true;
    std::this_thread::sleep_for(50ms);
  }
  return condition();
}

struct PingResult {
  grpc::Status status;
  std::string server_name;  // common name of the certificate the server presented
};

PingResult ping(grpc::Channel& channel) {
  auto stub = test::Pipe::NewStub(std::shared_ptr<grpc::Channel>(&channel, [](grpc::Channel*) {}));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 5s);
  test::Chunk request, response;
  PingResult result;
  result.status = stub->Ping(&context, request, &response);
  if (auto auth = context.auth_context()) {
    for (const auto& name : auth->FindPropertyValues("x509_common_name")) result.server_name.assign(name.data(), name.size());
  }
  return result;
}

double counter(Metrics& metrics, const std::string& name, const Labels& labels = {}) {
  return metrics.counter(name, "", labels).Value();
}

// A mutual-TLS server whose certificate files live in a directory the test rewrites.
struct RotatingServer {
  test::CertificateAuthority ca{"rotation CA"};
  test::TempDir dir;
  std::string cert_file, key_file, client_ca_file;
  Metrics metrics;
  test::PipeService service;
  std::unique_ptr<ServerRunner> server;

  explicit RotatingServer(const std::string& server_name, std::vector<std::string> allow = {},
                          std::chrono::milliseconds reload = kReload) {
    const test::Certificate own = ca.issue(server_name);
    cert_file = dir.write("server.crt", own.cert_pem);
    key_file = dir.write("server.key", own.key_pem);
    client_ca_file = dir.write("client-ca.crt", ca.cert_pem());
    ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.announce = false;
    options.tls_cert_file = cert_file;
    options.tls_key_file = key_file;
    options.tls_client_ca_file = client_ca_file;
    options.tls_client_allow = std::move(allow);
    options.tls_reload_interval = reload;
    server = std::make_unique<ServerRunner>(options, &metrics);
    server->add_service(&service, test::Pipe::service_full_name());
    server->start();
  }

  std::string target() const { return "127.0.0.1:" + std::to_string(server->port()); }

  // A client of the server's CA presenting a certificate for `client_name`; every channel it
  // makes has a connection of its own (so a new channel means a new handshake).
  ChannelOptions client(const std::string& client_name, std::chrono::milliseconds reload = 0ms) const {
    const test::Certificate own = ca.issue(client_name);
    ChannelOptions options;
    options.tls = true;
    options.tls_ca_file = dir.write("ca.crt", ca.cert_pem());
    options.tls_server_name = "localhost";
    options.tls_cert_file = dir.write(client_name + ".crt", own.cert_pem);
    options.tls_key_file = dir.write(client_name + ".key", own.key_pem);
    options.own_connection = true;
    options.tls_reload_interval = reload;
    return options;
  }

  double reloads(const std::string& result) {
    return counter(metrics, "slamcast_tls_reloads_total", {{"result", result}});
  }
};

TEST(TlsReload, NewConnectionsGetTheRotatedServerCertificate) {
  RotatingServer s("server-1");
  const ChannelMaker client(s.client("viewer"));
  const auto first = client.make(s.target());
  ASSERT_TRUE(ping(*first).status.ok());
  EXPECT_EQ(ping(*first).server_name, "server-1");
  EXPECT_GT(s.metrics.gauge("slamcast_tls_certificate_expiry_timestamp_seconds", "").Value(),
            static_cast<double>(std::time(nullptr)));

  // As a secret volume would: each file replaced whole, the key first (in between, the new key
  // and the old certificate do not match: refused, not used).
  const test::Certificate next = s.ca.issue("server-2");
  s.dir.replace("server.key", next.key_pem);
  s.dir.replace("server.crt", next.cert_pem);
  EXPECT_TRUE(eventually([&] { return ping(*client.make(s.target())).server_name == "server-2"; }))
      << "no new connection saw the rotated certificate";
  EXPECT_GE(s.reloads("applied"), 1);
  // The connection made before the rotation is not cut.
  EXPECT_TRUE(ping(*first).status.ok());
}

TEST(TlsReload, BrokenRotatedFilesKeepTheLastGoodCredentials) {
  RotatingServer s("server-1");
  const ChannelMaker client(s.client("viewer"));
  const test::Certificate next = s.ca.issue("server-2");

  // A half-written certificate.
  s.dir.replace("server.crt", next.cert_pem.substr(0, next.cert_pem.size() / 2));
  ASSERT_TRUE(eventually([&] { return s.reloads("rejected") == 1; }));
  std::this_thread::sleep_for(1500ms);  // longer than gRPC's refresh of what it was handed
  PingResult result = ping(*client.make(s.target()));
  EXPECT_TRUE(result.status.ok()) << result.status.error_message();
  EXPECT_EQ(result.server_name, "server-1");

  // A complete certificate, but the key on disk is still the old one's.
  s.dir.replace("server.crt", next.cert_pem);
  ASSERT_TRUE(eventually([&] { return s.reloads("rejected") == 2; }));
  // And a client CA file that is no certificate at all.
  s.dir.replace("client-ca.crt", "-----BEGIN CERTIFICATE-----\ntruncat");
  ASSERT_TRUE(eventually([&] { return s.reloads("rejected") == 3; }));
  std::this_thread::sleep_for(1500ms);
  result = ping(*client.make(s.target()));
  EXPECT_TRUE(result.status.ok()) << result.status.error_message();
  EXPECT_EQ(result.server_name, "server-1");
  EXPECT_EQ(s.reloads("applied"), 0);
  EXPECT_EQ(s.reloads("rejected"), 3) << "a broken version is counted once, not at every check";

  // The files are made whole: taken.
  s.dir.replace("server.key", next.key_pem);
  s.dir.replace("client-ca.crt", s.ca.cert_pem());
  EXPECT_TRUE(eventually([&] { return ping(*client.make(s.target())).server_name == "server-2"; }));
  EXPECT_TRUE(ping(*client.make(s.target())).status.ok());
}

TEST(TlsReload, NewConnectionsPresentTheRotatedClientCertificate) {
  // The server admits client-b only; the client starts as client-a and is rotated to client-b.
  RotatingServer s("server-1", {"cn:client-b"});
  ChannelOptions options = s.client("client-a", kReload);
  const ChannelMaker client(options);
  EXPECT_EQ(ping(*client.make(s.target())).status.error_code(), grpc::StatusCode::PERMISSION_DENIED);

  const test::Certificate rotated = s.ca.issue("client-b");
  s.dir.replace(std::filesystem::path(options.tls_key_file).filename().string(), rotated.key_pem);
  s.dir.replace(std::filesystem::path(options.tls_cert_file).filename().string(), rotated.cert_pem);
  EXPECT_TRUE(eventually([&] { return ping(*client.make(s.target())).status.ok(); }))
      << "no new connection presented the rotated client certificate";

  // A broken rotation on the client side: it keeps presenting client-b.
  s.dir.replace(std::filesystem::path(options.tls_cert_file).filename().string(), "not a certificate\n");
  std::this_thread::sleep_for(kReload * 3 + 1500ms);
  const PingResult result = ping(*client.make(s.target()));
  EXPECT_TRUE(result.status.ok()) << result.status.error_message();
}

TEST(TlsReload, ZeroIntervalReadsTheFilesOnce) {
  RotatingServer s("server-1", {}, 0ms);
  const ChannelMaker client(s.client("viewer"));
  const test::Certificate next = s.ca.issue("server-2");
  s.dir.replace("server.key", next.key_pem);
  s.dir.replace("server.crt", next.cert_pem);
  std::this_thread::sleep_for(1500ms);
  EXPECT_EQ(ping(*client.make(s.target())).server_name, "server-1");
  EXPECT_EQ(s.reloads("applied"), 0);
}

TEST(TlsReload, WatcherChecksFilesAtStartWithTheSettingsNames) {
  test::CertificateAuthority ca;
  test::TempDir dir;
  const test::Certificate own = ca.issue("x");
  TlsFiles files;
  files.cert_file = dir.write("x.crt", own.cert_pem);
  files.key_file = dir.write("x.key", ca.issue("y").key_pem);
  files.cert_setting = "--tls-cert";
  files.key_setting = "--tls-key";
  try {
    TlsFileWatcher::watch(files, 1s);
    FAIL() << "a key of another certificate was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_EQ(std::string(e.what()), "--tls-key: '" + files.key_file + "' is not the key of the certificate '" +
                                         files.cert_file + "'");
  }
  files.key_file = dir.write("x.key", own.key_pem);
  EXPECT_THROW(TlsFileWatcher::watch(files, 0ms), Error);
  const auto watcher = TlsFileWatcher::watch(files, 1s);
  EXPECT_EQ(TlsFileWatcher::watch(files, 1s), watcher) << "one watcher per files and interval";
  EXPECT_GT(watcher->certificate_expiry(), std::chrono::system_clock::now());
  // A chain cut short after its first certificate's end line is a chain of one; cut inside a
  // certificate, it is refused.
  const std::string chain = own.cert_pem + ca.cert_pem();
  dir.write("chain.crt", chain.substr(0, chain.size() - 40));
  EXPECT_THROW(read_pem_certificates(dir.path() + "/chain.crt", "--tls-cert"), Error);
  dir.write("chain.crt", chain);
  EXPECT_EQ(read_pem_certificates(dir.path() + "/chain.crt", "--tls-cert"), chain);
}

// The flags, through a service binary: rotation and identities configured by the environment
// (what a Kubernetes pod does), and bad values that stop the process naming the flag.
TEST(TlsReloadProcess, FlagsAndEnvironment) {
  test::CertificateAuthority ca;
  test::TempDir dir;
  const test::Certificate own = ca.issue("server-1");
  const std::string cert = dir.write("tls.crt", own.cert_pem), key = dir.write("tls.key", own.key_pem),
                    roots = dir.write("ca.crt", ca.cert_pem());
  const std::vector<std::string> env = {"SLAMCAST_TLS_CERT=" + cert,         "SLAMCAST_TLS_KEY=" + key,
                                        "SLAMCAST_TLS_CLIENT_CA=" + roots,   "SLAMCAST_TLS_RELOAD_INTERVAL=250ms",
                                        "SLAMCAST_TLS_CLIENT_ALLOW=cn:gateway-*,slamcast.test.Pipe/Stream=cn:x",
                                        "SLAMCAST_LOG_LEVEL=warn",           "SLAMCAST_METRICS_LISTEN=127.0.0.1:0"};
  test::Subprocess server({RPC_TEST_SERVER}, env);
  std::string listening, metrics;
  for (int i = 0; i < 2; ++i) {
    const auto line = server.read_line();
    ASSERT_TRUE(line.has_value()) << server.output();
    if (line->rfind("listening on ", 0) == 0) listening = line->substr(13);
    if (line->rfind("metrics on ", 0) == 0) metrics = line->substr(11);
  }
  const auto client = [&](const std::string& name) {
    const test::Certificate c = ca.issue(name);
    ChannelOptions options;
    options.tls = true;
    options.tls_ca_file = roots;
    options.tls_server_name = "localhost";
    options.tls_cert_file = dir.write(name + ".crt", c.cert_pem);
    options.tls_key_file = dir.write(name + ".key", c.key_pem);
    options.own_connection = true;
    options.tls_reload_interval = 0ms;
    return std::make_unique<ChannelMaker>(options);
  };
  const auto gateway = client("gateway-0"), viewer = client("viewer");
  EXPECT_TRUE(ping(*gateway->make(listening)).status.ok());
  EXPECT_EQ(ping(*viewer->make(listening)).status.error_code(), grpc::StatusCode::PERMISSION_DENIED);

  const test::Certificate next = ca.issue("server-2");
  dir.replace("tls.key", next.key_pem);
  dir.replace("tls.crt", next.cert_pem);
  EXPECT_TRUE(eventually([&] { return ping(*gateway->make(listening)).server_name == "server-2"; }));
  const HostPort metrics_address = parse_host_port(metrics);
  const auto scraped = test::http_get("127.0.0.1", metrics_address.port, "/metrics");
  EXPECT_GE(test::prometheus_value(scraped.body, "slamcast_tls_reloads_total", "result=\"applied\"").value_or(0), 1)
      << scraped.body;
  EXPECT_EQ(test::prometheus_value(scraped.body, "slamcast_tls_client_denied_total"), 1) << scraped.body;
  server.signal(SIGTERM);
  EXPECT_EQ(server.wait(), 0);

  // Bad values: the process stops before listening, naming the flag.
  for (const auto& [flag, value, reason] :
       {std::tuple<std::string, std::string, std::string>{"--tls-reload-interval", "soon", "is not a duration"},
        {"--tls-reload-interval", "-5s", "is not a duration"},
        {"--tls-client-allow", "bad scope=cn:x", "'bad scope' is not a service"},
        {"--tls-client-allow", "dns:", "has no identity pattern"}}) {
    const test::CommandResult result = test::run_command(
        {"/bin/sh", "-c", std::string(RPC_TEST_SERVER) + " " + flag + " '" + value + "' 2>&1"}, env);
    EXPECT_NE(result.exit_code, 0) << result.out;
    EXPECT_NE(result.out.find(flag), std::string::npos) << result.out;
    EXPECT_NE(result.out.find(reason), std::string::npos) << result.out;
    EXPECT_EQ(result.out.find("listening on"), std::string::npos) << result.out;
  }
  const test::CommandResult no_ca = test::run_command(
      {"/bin/sh", "-c", std::string(RPC_TEST_SERVER) + " --tls-client-allow cn:x 2>&1"},
      {"SLAMCAST_TLS_CERT=" + cert, "SLAMCAST_TLS_KEY=" + key});
  EXPECT_EQ(no_ca.exit_code, 1) << no_ca.out;
  EXPECT_NE(no_ca.out.find("--tls-client-allow names client certificate identities: it needs --tls-client-ca"),
            std::string::npos)
      << no_ca.out;
}

}  // namespace
}  // namespace slamcast::rpc
