// --tls-client-allow: the rules on their own, then real mutual-TLS servers on loopback that
// admit some identities of their client CA and refuse others with PERMISSION_DENIED.

#include <gtest/gtest.h>

#include "grpc/health/v1/health.grpc.pb.h"
#include "pipe_service.h"
#include "slamcast/core/error.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/client_identity.h"
#include "slamcast/rpc/metrics.h"
#include "slamcast/rpc/server.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

using namespace std::chrono_literals;
using grpc::StatusCode;

PeerIdentity peer(std::string cn, std::vector<std::string> dns = {}, std::vector<std::string> uris = {}) {
  return {std::move(cn), std::move(dns), std::move(uris)};
}

TEST(ClientAllowList, PatternsOfEachKind) {
  const ClientAllowList allow({"dns:*.gateway.slamcast.svc", "uri:spiffe://slamcast/ns/prod/sa/*", "cn:operator",
                               "reconstruction-0"});
  const std::string method = "/slamcast.v1.Explore/Stream";
  EXPECT_FALSE(allow.check(method, peer("x", {"eu-1.gateway.slamcast.svc"})));
  EXPECT_FALSE(allow.check(method, peer("x", {"EU-1.Gateway.slamcast.SVC"}))) << "DNS names ignore case";
  EXPECT_TRUE(allow.check(method, peer("x", {"gateway.slamcast.svc"}))) << "'*.' needs a label before the dot";
  EXPECT_FALSE(allow.check(method, peer("x", {}, {"spiffe://slamcast/ns/prod/sa/gateway"})));
  EXPECT_TRUE(allow.check(method, peer("x", {}, {"spiffe://slamcast/ns/dev/sa/gateway"})));
  EXPECT_TRUE(allow.check(method, peer("x", {}, {"SPIFFE://slamcast/ns/prod/sa/gateway"}))) << "URIs are exact";
  EXPECT_FALSE(allow.check(method, peer("operator")));
  EXPECT_TRUE(allow.check(method, peer("Operator"))) << "common names are exact";
  EXPECT_TRUE(allow.check(method, peer("x", {"operator"}))) << "cn: does not match DNS names";
  // A bare pattern matches any of the three.
  EXPECT_FALSE(allow.check(method, peer("reconstruction-0")));
  EXPECT_FALSE(allow.check(method, peer("x", {"reconstruction-0"})));
  EXPECT_FALSE(allow.check(method, peer("x", {}, {"reconstruction-0"})));
  EXPECT_TRUE(allow.check(method, peer("", {}, {})));

  const auto denial = allow.check(method, peer("mallory", {"mallory.example"}, {"spiffe://evil/m"}));
  ASSERT_TRUE(denial);
  EXPECT_EQ(*denial,
            "the client certificate (CN=mallory, DNS:mallory.example, URI:spiffe://evil/m) may not call "
            "/slamcast.v1.Explore/Stream: no --tls-client-allow rule of this server admits it");
}

TEST(ClientAllowList, MostSpecificScopeDecides) {
  const ClientAllowList allow({"dns:gateway", "slamcast.v1.Ingest=dns:reconstruction",
                               "slamcast.v1.Ingest/Stream=dns:importer", "/slamcast.v1.Admin=cn:operator"});
  const PeerIdentity gateway = peer("", {"gateway"}), reconstruction = peer("", {"reconstruction"}),
                     importer = peer("", {"importer"}), op = peer("operator");
  // Unscoped rules: every service without rules of its own.
  EXPECT_FALSE(allow.check("/slamcast.v1.Explore/Stream", gateway));
  EXPECT_TRUE(allow.check("/slamcast.v1.Explore/Stream", reconstruction));
  // Service rules replace the unscoped ones for that service ...
  EXPECT_FALSE(allow.check("/slamcast.v1.Ingest/Acknowledge", reconstruction));
  EXPECT_TRUE(allow.check("/slamcast.v1.Ingest/Acknowledge", gateway));
  // ... and method rules the service's for that method.
  EXPECT_FALSE(allow.check("/slamcast.v1.Ingest/Stream", importer));
  EXPECT_TRUE(allow.check("/slamcast.v1.Ingest/Stream", reconstruction));
  EXPECT_FALSE(allow.check("/slamcast.v1.Admin/DeleteScene", op));
  EXPECT_TRUE(allow.check("/slamcast.v1.Admin/DeleteScene", gateway));
  // Health is left out of unscoped rules: probes need a certificate of the CA, not a listed one.
  EXPECT_FALSE(allow.check("/grpc.health.v1.Health/Check", importer));
  const ClientAllowList probes({"dns:gateway", "grpc.health.v1.Health=cn:probe"});
  EXPECT_TRUE(probes.check("/grpc.health.v1.Health/Check", gateway));
  EXPECT_FALSE(probes.check("/grpc.health.v1.Health/Watch", peer("probe")));
  // Only scoped rules: the other services stay open to every certificate of the CA.
  const ClientAllowList ingest_only({"slamcast.v1.Ingest=dns:reconstruction"});
  EXPECT_FALSE(ingest_only.check("/slamcast.v1.Explore/Stream", gateway));
  EXPECT_TRUE(ingest_only.check("/slamcast.v1.Ingest/Stream", gateway));
  EXPECT_TRUE(ClientAllowList().empty());
  EXPECT_FALSE(ClientAllowList().check("/a.B/C", peer("")));
}

TEST(ClientAllowList, MalformedRulesNameTheSetting) {
  EXPECT_FALSE(ClientAllowList::rule_error("uri:spiffe://x/y?a=b")) << "a '=' after ':' belongs to the pattern";
  EXPECT_FALSE(ClientAllowList::rule_error("*"));
  EXPECT_FALSE(ClientAllowList::rule_error("pkg.Svc/Method=name"));
  for (const char* bad : {"", "dns:", "uri:", "pkg.Svc=", "bad scope=cn:x", "pkg.Svc/=x", "pkg.Svc/M/N=x", ".pkg=x",
                          "pkg.Svc/Me-thod=x"}) {
    EXPECT_TRUE(ClientAllowList::rule_error(bad)) << "'" << bad << "'";
  }
  try {
    const ClientAllowList allow({"dns:ok", "bad scope=cn:x"});
    FAIL() << "a malformed rule was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_EQ(std::string(e.what()).rfind("--tls-client-allow: 'bad scope' is not a service", 0), 0) << e.what();
  }
}

// A mutual-TLS server and clients of its client CA with the identities the tests pick.
struct AllowListServer {
  test::CertificateAuthority ca{"internal CA"};
  test::TempDir dir;
  Metrics metrics;
  test::PipeService service;
  std::unique_ptr<ServerRunner> server;

  explicit AllowListServer(std::vector<std::string> allow) {
    const test::Certificate own = ca.issue("model-server");
    ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.announce = false;
    options.tls_cert_file = dir.write("server.crt", own.cert_pem);
    options.tls_key_file = dir.write("server.key", own.key_pem);
    options.tls_client_ca_file = dir.write("ca.crt", ca.cert_pem());
    options.tls_client_allow = std::move(allow);
    server = std::make_unique<ServerRunner>(options, &metrics);
    server->add_service(&service, test::Pipe::service_full_name());
    server->start();
  }

  std::shared_ptr<grpc::Channel> client(const std::string& cn, const std::string& names) {
    const test::Certificate own = ca.issue(cn, names);
    ChannelOptions options;
    options.target = "127.0.0.1:" + std::to_string(server->port());
    options.tls = true;
    options.tls_ca_file = dir.path() + "/ca.crt";
    options.tls_server_name = "localhost";
    options.tls_cert_file = dir.write(cn + ".crt", own.cert_pem);
    options.tls_key_file = dir.write(cn + ".key", own.key_pem);
    options.own_connection = true;
    return make_channel(options);
  }

  double denied() { return metrics.counter("slamcast_tls_client_denied_total", "").Value(); }
};

grpc::Status ping(const std::shared_ptr<grpc::Channel>& channel) {
  auto stub = test::Pipe::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 5s);
  test::Chunk request, response;
  return stub->Ping(&context, request, &response);
}

grpc::Status stream_echo(const std::shared_ptr<grpc::Channel>& channel) {
  auto stub = test::Pipe::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 5s);
  auto stream = stub->Stream(&context);
  test::Chunk chunk;
  chunk.set_command(test::Chunk::ECHO);
  if (stream->Write(chunk) && stream->Read(&chunk)) stream->WritesDone();
  return stream->Finish();
}

grpc::Status health(const std::shared_ptr<grpc::Channel>& channel, grpc::health::v1::HealthCheckResponse* response) {
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 5s);
  return stub->Check(&context, {}, response);
}

TEST(ClientIdentity, ListedIdentitiesPassOthersOfTheSameCaAreDenied) {
  AllowListServer s({"dns:*.allowed.example", "uri:spiffe://slamcast/ns/prod/*"});
  EXPECT_TRUE(ping(s.client("gw", "DNS:gw-0.allowed.example")).ok());
  EXPECT_TRUE(ping(s.client("viewer", "URI:spiffe://slamcast/ns/prod/viewer")).ok());

  const auto intruder = s.client("intruder", "DNS:intruder.example,URI:spiffe://slamcast/ns/dev/x");
  const grpc::Status denied = ping(intruder);
  EXPECT_EQ(denied.error_code(), StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(denied.error_message(),
            "the client certificate (CN=intruder, DNS:intruder.example, URI:spiffe://slamcast/ns/dev/x) may not call "
            "/slamcast.test.Pipe/Ping: no --tls-client-allow rule of this server admits it");
  EXPECT_EQ(stream_echo(intruder).error_code(), StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(s.denied(), 2);
  EXPECT_EQ(s.service.stats.started.load(), 0) << "a refused call never reaches the service";
  // The server keeps serving the others, also on a connection made before.
  const auto gateway = s.client("gw-1", "DNS:gw-1.allowed.example");
  EXPECT_TRUE(ping(gateway).ok());
  EXPECT_TRUE(stream_echo(gateway).ok());
  // Health checks need a certificate of the CA, not a listed identity (probes).
  grpc::health::v1::HealthCheckResponse response;
  ASSERT_TRUE(health(intruder, &response).ok());
  EXPECT_EQ(response.status(), grpc::health::v1::HealthCheckResponse::SERVING);
}

TEST(ClientIdentity, PerMethodAndHealthRules) {
  AllowListServer s({"cn:viewer", "slamcast.test.Pipe/Stream=cn:streamer", "grpc.health.v1.Health=cn:probe"});
  const auto viewer = s.client("viewer", "DNS:viewer.example");
  const auto streamer = s.client("streamer", "DNS:streamer.example");
  const auto probe = s.client("probe", "DNS:probe.example");
  EXPECT_TRUE(ping(viewer).ok());
  EXPECT_EQ(stream_echo(viewer).error_code(), StatusCode::PERMISSION_DENIED);
  EXPECT_TRUE(stream_echo(streamer).ok());
  EXPECT_EQ(ping(streamer).error_code(), StatusCode::PERMISSION_DENIED);
  grpc::health::v1::HealthCheckResponse response;
  EXPECT_EQ(health(viewer, &response).error_code(), StatusCode::PERMISSION_DENIED);
  EXPECT_TRUE(health(probe, &response).ok());
}

TEST(ClientIdentity, BadSettingsAreInvalidArguments) {
  test::CertificateAuthority ca;
  test::TempDir dir;
  const test::Certificate own = ca.issue("server");
  ServerOptions options;
  options.listen = "127.0.0.1:0";
  options.announce = false;
  options.tls_cert_file = dir.write("server.crt", own.cert_pem);
  options.tls_key_file = dir.write("server.key", own.key_pem);
  options.tls_client_allow = {"cn:someone"};
  const auto start_error = [](const ServerOptions& o) -> std::string {
    try {
      ServerRunner server(o);
      server.start();
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
      return e.what();
    }
    return "started";
  };
  EXPECT_EQ(start_error(options), "--tls-client-allow names client certificate identities: it needs --tls-client-ca");
  options.tls_client_ca_file = dir.write("ca.crt", ca.cert_pem());
  options.tls_client_allow = {"no such=thing"};
  EXPECT_NE(start_error(options).find("--tls-client-allow: 'no such' is not a service"), std::string::npos);
  options.tls_client_allow = {};
  options.tls_reload_interval = -1ms;
  EXPECT_EQ(start_error(options), "--tls-reload-interval must not be negative");
}

}  // namespace
}  // namespace slamcast::rpc
