// The gateway's connections to its backends over TLS and mutual TLS: real handshakes on
// loopback against test backends that require client certificates, the settings of each backend
// service on their own, bad settings refused at start, and the binary configured through the
// environment.

#include <gtest/gtest.h>

#include <csignal>
#include <thread>

#include "fixture.h"
#include "slamcast/core/error.h"
#include "slamcast/rpc/cli.h"
#include "test_backend.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

using namespace std::chrono_literals;
using grpc::StatusCode;
using rpc::Role;

// An internal CA that signs the backends' certificates (for "localhost", 127.0.0.1) and the
// gateway's client certificate, and another CA the backends do not trust.
struct InternalPki {
  TempDir dir;
  CertificateAuthority ca{"internal CA"}, other_ca{"other CA"};
  std::string roots, backend_cert, backend_key, gateway_cert, gateway_key, foreign_cert, foreign_key;
  InternalPki() {
    roots = dir.write("ca.crt", ca.cert_pem());
    const Certificate backend = ca.issue("localhost");
    backend_cert = dir.write("backend.crt", backend.cert_pem);
    backend_key = dir.write("backend.key", backend.key_pem);
    const Certificate gateway = ca.issue("gateway-0");
    gateway_cert = dir.write("gateway.crt", gateway.cert_pem);
    gateway_key = dir.write("gateway.key", gateway.key_pem);
    const Certificate foreign = other_ca.issue("gateway-x");
    foreign_cert = dir.write("foreign.crt", foreign.cert_pem);
    foreign_key = dir.write("foreign.key", foreign.key_pem);
  }
  // A backend server that requires client certificates of `ca`.
  TestBackendTls backend_tls() const { return {backend_cert, backend_key, roots, {}}; }
  // The gateway's settings towards such backends, presenting `cert` / `key` when given.
  rpc::ClientTlsFlags gateway_tls(const std::string& cert = "", const std::string& key = "") const {
    rpc::ClientTlsFlags tls;
    tls.ca_file = roots;
    tls.server_name = "localhost";
    tls.cert_file = cert;
    tls.key_file = key;
    return tls;
  }
};

bool explore_joins(const GatewayUnderTest& gateway, grpc::Status* status = nullptr) {
  Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
  const bool joined = viewer.join("lab").has_value();
  const grpc::Status finished = viewer.finish();
  if (status != nullptr) *status = finished;
  return joined && finished.ok();
}

TEST(GatewayBackendTls, RelaysToBackendsThatRequireItsClientCertificate) {
  InternalPki pki;
  TestBackend model_server(100, 0, pki.backend_tls());
  TestBackend reconstruction(100, 0, pki.backend_tls());
  auto options = GatewayUnderTest::options(model_server.address(), reconstruction.address());
  options.model_server_tls = pki.gateway_tls(pki.gateway_cert, pki.gateway_key);
  options.reconstruction_tls = pki.gateway_tls(pki.gateway_cert, pki.gateway_key);
  GatewayUnderTest gateway(options);

  Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
  ASSERT_TRUE(viewer.join("lab").has_value());
  const auto batch = viewer.request(100);
  ASSERT_TRUE(batch.has_value());
  EXPECT_TRUE(batch->complete());
  EXPECT_TRUE(viewer.finish().ok());
  EXPECT_EQ(model_server.stats.explore_streams.load(), 1);

  Camera camera(channel_to(gateway.address()), token("lab", Role::kCapture));
  camera.hello("lab");
  const auto accepted = camera.read();
  ASSERT_TRUE(accepted.has_value());
  EXPECT_TRUE(accepted->has_accepted());
  EXPECT_TRUE(camera.finish().ok());
  EXPECT_EQ(reconstruction.stats.capture_streams.load(), 1);
}

// Without a client certificate, with one of another CA, or in plaintext, the backend refuses
// the handshake: the client gets UNAVAILABLE (as for an unreachable replica) and nothing reaches
// the backend, which goes on serving a gateway with the right certificate.
TEST(GatewayBackendTls, BackendsRefuseAGatewayWithoutTheirClientCertificate) {
  InternalPki pki;
  TestBackend backend(100, 0, pki.backend_tls());
  const auto refused = [&](const rpc::ClientTlsFlags& tls, const char* what) {
    auto options = GatewayUnderTest::options(backend.address());
    options.model_server_tls = tls;
    GatewayUnderTest gateway(options);
    grpc::Status status;
    EXPECT_FALSE(explore_joins(gateway, &status)) << what;
    EXPECT_EQ(status.error_code(), StatusCode::UNAVAILABLE) << what << ": " << status.error_message();
    EXPECT_EQ(gateway.metric("slamcast_gateway_backend_errors_total", "service=\"explore\""), 1) << what;
  };
  refused(pki.gateway_tls(), "no client certificate");
  refused(pki.gateway_tls(pki.foreign_cert, pki.foreign_key), "a certificate of another CA");
  refused(rpc::ClientTlsFlags{}, "plaintext");
  EXPECT_EQ(backend.stats.explore_streams.load(), 0) << "a refused handshake must not reach the backend";

  auto options = GatewayUnderTest::options(backend.address());
  options.model_server_tls = pki.gateway_tls(pki.gateway_cert, pki.gateway_key);
  GatewayUnderTest trusted(options);
  EXPECT_TRUE(explore_joins(trusted));
  EXPECT_EQ(backend.stats.explore_streams.load(), 1);
}

// Each backend service has its own settings: mutual TLS to the model servers, plaintext to the
// reconstruction replicas, and TLS without a client certificate to a backend that asks for none.
TEST(GatewayBackendTls, EachBackendServiceHasItsOwnSettings) {
  InternalPki pki;
  TestBackend model_server(100, 0, pki.backend_tls());
  TestBackend plaintext_reconstruction(100);
  auto options = GatewayUnderTest::options(model_server.address(), plaintext_reconstruction.address());
  options.model_server_tls = pki.gateway_tls(pki.gateway_cert, pki.gateway_key);
  GatewayUnderTest gateway(options);
  EXPECT_TRUE(explore_joins(gateway));
  Camera camera(channel_to(gateway.address()), token("lab", Role::kCapture));
  camera.hello("lab");
  ASSERT_TRUE(camera.read().has_value());
  EXPECT_TRUE(camera.finish().ok());

  TestBackend tls_only(100, 0, {pki.backend_cert, pki.backend_key, "", {}});
  auto server_auth = GatewayUnderTest::options(tls_only.address());
  server_auth.model_server_tls = pki.gateway_tls();
  GatewayUnderTest server_auth_gateway(server_auth);
  EXPECT_TRUE(explore_joins(server_auth_gateway));
}

TEST(GatewayBackendTls, BadSettingsAreRefusedAtStart) {
  InternalPki pki;
  const auto error_of = [](const gateway::GatewayOptions& options) -> std::string {
    rpc::Metrics metrics;
    try {
      gateway::Gateway gateway(options, metrics);
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << e.what();
      return e.what();
    }
    return "accepted";
  };
  const auto with_model_server_tls = [](const rpc::ClientTlsFlags& tls) {
    auto options = GatewayUnderTest::options("127.0.0.1:1", "127.0.0.1:2");
    options.model_server_tls = tls;
    return options;
  };
  rpc::ClientTlsFlags cert_only = pki.gateway_tls(pki.gateway_cert);
  EXPECT_NE(error_of(with_model_server_tls(cert_only)).find("--model-server-tls-cert and --model-server-tls-key go together"),
            std::string::npos);
  rpc::ClientTlsFlags missing_ca = pki.gateway_tls();
  missing_ca.ca_file = pki.dir.path() + "/missing.crt";
  EXPECT_EQ(error_of(with_model_server_tls(missing_ca)), "--model-server-tls-ca: cannot read '" + missing_ca.ca_file + "'");
  rpc::ClientTlsFlags key_as_ca = pki.gateway_tls();
  key_as_ca.ca_file = pki.gateway_key;
  EXPECT_EQ(error_of(with_model_server_tls(key_as_ca)),
            "--model-server-tls-ca: '" + pki.gateway_key + "' holds no PEM certificate");
  rpc::ClientTlsFlags wrong_key = pki.gateway_tls(pki.gateway_cert, pki.foreign_key);
  EXPECT_NE(error_of(with_model_server_tls(wrong_key)).find("--model-server-tls-key: '" + pki.foreign_key +
                                                            "' is not the key of the certificate"),
            std::string::npos);
  rpc::ClientTlsFlags name_only;
  name_only.server_name = "localhost";
  auto reconstruction_name_only = GatewayUnderTest::options("127.0.0.1:1", "127.0.0.1:2");
  reconstruction_name_only.reconstruction_tls = name_only;
  EXPECT_NE(error_of(reconstruction_name_only).find("--reconstruction-tls-server-name needs --reconstruction-tls"),
            std::string::npos);
  // A certificate alone implies TLS.
  EXPECT_EQ(error_of(with_model_server_tls(pki.gateway_tls(pki.gateway_cert, pki.gateway_key))), "accepted");
}

// The gateway re-reads its backend client certificate (--tls-reload-interval): after a rotation,
// new backend connections present the new one. The backend admits only the rotated identity and
// restarts on its port after the rotation, as a replica rolled with the new policy would.
TEST(GatewayBackendTls, NewBackendConnectionsPresentTheRotatedClientCertificate) {
  InternalPki pki;
  TestBackendTls backend_tls = pki.backend_tls();
  backend_tls.client_allow = {"cn:gateway-1"};
  auto model_server = std::make_unique<TestBackend>(100, 0, backend_tls);
  const int port = model_server->port();
  auto options = GatewayUnderTest::options(model_server->address());
  options.model_server_tls = pki.gateway_tls(pki.gateway_cert, pki.gateway_key);  // gateway-0
  options.tls_reload_interval = 200ms;
  GatewayUnderTest gateway(options);
  EXPECT_FALSE(explore_joins(gateway)) << "the backend admits gateway-1 only";
  EXPECT_EQ(model_server->stats.explore_streams.load(), 0);

  const Certificate rotated = pki.ca.issue("gateway-1");
  pki.dir.replace("gateway.key", rotated.key_pem);
  pki.dir.replace("gateway.crt", rotated.cert_pem);
  std::this_thread::sleep_for(1500ms);  // the gateway's check, then gRPC's refresh of its copy
  model_server.reset();
  model_server = std::make_unique<TestBackend>(100, port, backend_tls);
  bool joined = false;
  for (const auto deadline = std::chrono::steady_clock::now() + 15s;
       !joined && std::chrono::steady_clock::now() < deadline; std::this_thread::sleep_for(100ms)) {
    joined = explore_joins(gateway);
  }
  EXPECT_TRUE(joined) << "the gateway did not present its rotated certificate";
  EXPECT_GE(model_server->stats.explore_streams.load(), 1);
}

// The binary, configured through the environment as a chart would: relays to a backend that
// requires its client certificate; a missing key file stops it at start with the flag's name.
TEST(GatewayBackendTls, BinaryTakesTheSettingsFromTheEnvironment) {
  InternalPki pki;
  TestBackend backend(100, 0, pki.backend_tls());
  const std::string secret = pki.dir.write("secret", test_secret().bytes() + "\n");
  const std::vector<std::string> argv = {SLAMCAST_GATEWAY_BIN, "--listen",    "127.0.0.1:0", "--metrics-listen", "",
                                         "--log-level",        "warn", "--token-secret-file", secret};
  std::vector<std::string> env = {"SLAMCAST_MODEL_SERVER=" + backend.address(), "SLAMCAST_RECONSTRUCTION=",
                                  "SLAMCAST_MODEL_SERVER_TLS_CA=" + pki.roots,
                                  "SLAMCAST_MODEL_SERVER_TLS_SERVER_NAME=localhost",
                                  "SLAMCAST_MODEL_SERVER_TLS_CERT=" + pki.gateway_cert,
                                  "SLAMCAST_MODEL_SERVER_TLS_KEY=" + pki.gateway_key};
  {
    Subprocess process(argv, env);
    const auto listening = process.wait_for_line("listening on ");
    ASSERT_TRUE(listening.has_value()) << process.output();
    Viewer viewer(channel_to(*listening), token("lab", Role::kExplore));
    ASSERT_TRUE(viewer.join("lab").has_value());
    EXPECT_TRUE(viewer.finish().ok());
    EXPECT_EQ(backend.stats.explore_streams.load(), 1);
    process.signal(SIGTERM);
    EXPECT_EQ(process.wait(10s), 0);
  }
  env.back() = "SLAMCAST_MODEL_SERVER_TLS_KEY=" + pki.dir.path() + "/none.key";
  std::string command;
  for (const std::string& word : argv) command += "'" + word + "' ";
  const CommandResult refused = run_command({"/bin/sh", "-c", command + "2>&1"}, env);
  EXPECT_EQ(refused.exit_code, 1) << refused.out;
  EXPECT_NE(refused.out.find("--model-server-tls-key: cannot read '" + pki.dir.path() + "/none.key'"),
            std::string::npos)
      << refused.out;

  const CommandResult help = run_command({SLAMCAST_GATEWAY_BIN, "--help"});
  for (const std::string service : {"model-server", "reconstruction"}) {
    for (const std::string suffix : {"-tls", "-tls-ca", "-tls-server-name", "-tls-cert", "-tls-key"}) {
      EXPECT_NE(help.out.find("--" + service + suffix + " "), std::string::npos) << service + suffix;
      EXPECT_NE(help.out.find(rpc::CommandLine::env_name("--" + service + suffix)), std::string::npos);
    }
  }
}

}  // namespace
}  // namespace slamcast::test
