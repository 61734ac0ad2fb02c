// ServerRunner on real loopback ports: announcement, health, reflection, TLS, mutual TLS, limits, bind
// errors, drain; and a service binary driven through flags, environment and SIGTERM.

#include <gtest/gtest.h>

#include <csignal>
#include <optional>
#include <thread>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/security/credentials.h>

#include "grpc/health/v1/health.grpc.pb.h"
#include "pipe_service.h"
#include "slamcast/rpc/address.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/server.h"
#include "slamcast/v1/explore.grpc.pb.h"
#include "slamcast/v1/ingest.grpc.pb.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

using namespace std::chrono_literals;
using grpc::health::v1::Health;
using grpc::health::v1::HealthCheckRequest;
using grpc::health::v1::HealthCheckResponse;

ServerOptions loopback_options() {
  ServerOptions options;
  options.listen = "127.0.0.1:0";
  options.announce = false;
  return options;
}

std::shared_ptr<grpc::Channel> plain_channel(int port) {
  return grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials());
}

grpc::Status health_check(grpc::Channel& channel, const std::string& service, HealthCheckResponse* response) {
  auto stub = Health::NewStub(std::shared_ptr<grpc::Channel>(&channel, [](grpc::Channel*) {}));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 10s);
  HealthCheckRequest request;
  request.set_service(service);
  return stub->Check(&context, request, response);
}

grpc::Status ping(grpc::Channel& channel, const std::string& data = {}) {
  auto stub = test::Pipe::NewStub(std::shared_ptr<grpc::Channel>(&channel, [](grpc::Channel*) {}));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 10s);
  test::Chunk request, response;
  request.set_data(data);
  return stub->Ping(&context, request, &response);
}

TEST(Server, AnnouncesTheBoundPort) {
  test::PipeService service;
  ServerOptions options = loopback_options();
  options.announce = true;
  ServerRunner server(options);
  server.add_service(&service, test::Pipe::service_full_name());
  testing::internal::CaptureStdout();
  server.start();
  const std::string out = testing::internal::GetCapturedStdout();
  ASSERT_GT(server.port(), 0);
  EXPECT_EQ(server.address(), "127.0.0.1:" + std::to_string(server.port()));
  EXPECT_EQ(out, "listening on " + server.address() + "\n");
  EXPECT_TRUE(ping(*plain_channel(server.port())).ok());
}

TEST(Server, HealthPerService) {
  test::PipeService pipe;
  v1::Explore::CallbackService explore;  // unimplemented methods are fine for health
  ServerRunner server(loopback_options());
  server.add_service(&pipe, test::Pipe::service_full_name());
  server.add_service(&explore, v1::Explore::service_full_name());
  server.start();
  auto channel = plain_channel(server.port());
  HealthCheckResponse response;
  for (const std::string service : {"", "slamcast.test.Pipe", "slamcast.v1.Explore"}) {
    ASSERT_TRUE(health_check(*channel, service, &response).ok()) << service;
    EXPECT_EQ(response.status(), HealthCheckResponse::SERVING) << service;
  }
  EXPECT_EQ(health_check(*channel, "slamcast.v1.Ingest", &response).error_code(), grpc::StatusCode::NOT_FOUND);
  server.set_serving("slamcast.v1.Explore", false);
  ASSERT_TRUE(health_check(*channel, "slamcast.v1.Explore", &response).ok());
  EXPECT_EQ(response.status(), HealthCheckResponse::NOT_SERVING);
  ASSERT_TRUE(health_check(*channel, "slamcast.test.Pipe", &response).ok());
  EXPECT_EQ(response.status(), HealthCheckResponse::SERVING);
}

TEST(Server, DrainTurnsHealthNotServingFirst) {
  test::PipeService service;
  ServerOptions options = loopback_options();
  options.drain_timeout = 500ms;
  ServerRunner server(options);
  server.add_service(&service, test::Pipe::service_full_name());
  server.start();
  auto channel = plain_channel(server.port());
  auto stub = Health::NewStub(channel);
  grpc::ClientContext context;
  HealthCheckRequest request;
  request.set_service("slamcast.test.Pipe");
  auto watch = stub->Watch(&context, request);
  HealthCheckResponse response;
  ASSERT_TRUE(watch->Read(&response));
  EXPECT_EQ(response.status(), HealthCheckResponse::SERVING);
  std::atomic<bool> hook_ran{false};
  server.add_drain_hook([&] { hook_ran = true; });
  std::thread drain([&] { server.shutdown(); });
  bool saw_not_serving = false;
  while (watch->Read(&response)) saw_not_serving = saw_not_serving || response.status() == HealthCheckResponse::NOT_SERVING;
  drain.join();
  EXPECT_TRUE(saw_not_serving);
  EXPECT_TRUE(hook_ran.load());
  EXPECT_FALSE(ping(*channel).ok()) << "a drained server accepts no calls";
  server.shutdown();  // idempotent
  server.wait();
}

// The reflection service, spoken through the generic stub with the reflection messages from
// the generated pool (linked in by libgrpc++_reflection).
class ByteClient : public ClientBidiStream<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  std::vector<std::string> messages;

 protected:
  void on_message(grpc::ByteBuffer& buffer) override {
    std::vector<grpc::Slice> slices;
    ASSERT_TRUE(buffer.Dump(&slices).ok());
    std::string bytes;
    for (const auto& s : slices) bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
    messages.push_back(std::move(bytes));
  }
};

std::string reflection_query(int port, const std::string& field, const std::string& value) {
  const auto* pool = google::protobuf::DescriptorPool::generated_pool();
  const auto* request_type = pool->FindMessageTypeByName("grpc.reflection.v1alpha.ServerReflectionRequest");
  const auto* response_type = pool->FindMessageTypeByName("grpc.reflection.v1alpha.ServerReflectionResponse");
  if (request_type == nullptr || response_type == nullptr) return "reflection messages not linked";
  auto* factory = google::protobuf::MessageFactory::generated_factory();
  std::unique_ptr<google::protobuf::Message> request(factory->GetPrototype(request_type)->New());
  request->GetReflection()->SetString(request.get(), request_type->FindFieldByName(field), value);
  const std::string bytes = request->SerializeAsString();
  grpc::Slice slice(bytes);
  grpc::ByteBuffer buffer(&slice, 1);

  auto channel = plain_channel(port);
  grpc::GenericStub stub(channel);
  auto client = std::make_shared<ByteClient>();
  client->send(std::move(buffer));
  client->writes_done();
  client->start([&](grpc::ClientContext* context, grpc::ClientBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* r) {
    stub.PrepareBidiStreamingCall(context, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
                                  grpc::StubOptions(), r);
  });
  const grpc::Status status = client->wait();
  if (!status.ok()) return "reflection failed: " + status.error_message();
  if (client->messages.size() != 1) return "reflection answered " + std::to_string(client->messages.size()) + " times";
  std::unique_ptr<google::protobuf::Message> response(factory->GetPrototype(response_type)->New());
  if (!response->ParseFromString(client->messages[0])) return "unparsable reflection answer";
  return response->DebugString();
}

TEST(Server, ReflectionListsServicesAndServesTheProtos) {
  test::PipeService pipe;
  v1::Explore::CallbackService explore;
  ServerRunner server(loopback_options());
  server.add_service(&pipe, test::Pipe::service_full_name());
  server.add_service(&explore, v1::Explore::service_full_name());
  server.start();
  const std::string services = reflection_query(server.port(), "list_services", "");
  EXPECT_NE(services.find("slamcast.test.Pipe"), std::string::npos) << services;
  EXPECT_NE(services.find("slamcast.v1.Explore"), std::string::npos) << services;
  EXPECT_NE(services.find("grpc.health.v1.Health"), std::string::npos) << services;
  const std::string file = reflection_query(server.port(), "file_containing_symbol", "slamcast.v1.Explore");
  EXPECT_NE(file.find("file_descriptor_proto"), std::string::npos) << file;
  EXPECT_NE(file.find("slamcast/v1/explore.proto"), std::string::npos) << file;
}

TEST(Server, Tls) {
  const test::Certificate cert = test::make_self_signed_certificate();
  test::TempDir dir;
  test::PipeService service;
  ServerOptions options = loopback_options();
  options.tls_cert_file = dir.write("cert.pem", cert.cert_pem);
  options.tls_key_file = dir.write("key.pem", cert.key_pem);
  ServerRunner server(options);
  server.add_service(&service, test::Pipe::service_full_name());
  server.start();

  ChannelOptions tls;
  tls.target = "127.0.0.1:" + std::to_string(server.port());
  tls.tls = true;
  tls.tls_ca_file = options.tls_cert_file;
  tls.tls_server_name = "localhost";
  EXPECT_TRUE(ping(*make_channel(tls)).ok());

  ChannelOptions plaintext;
  plaintext.target = tls.target;
  EXPECT_EQ(ping(*make_channel(plaintext)).error_code(), grpc::StatusCode::UNAVAILABLE);

  ChannelOptions untrusted = tls;
  untrusted.tls_ca_file = dir.write("other.pem", test::make_self_signed_certificate().cert_pem);
  EXPECT_EQ(ping(*make_channel(untrusted)).error_code(), grpc::StatusCode::UNAVAILABLE);
}

// Mutual TLS: the server requires a client certificate signed by its client CA. Real
// handshakes on loopback, each attempt on a connection of its own.
struct MutualTlsFiles {
  test::TempDir dir;
  test::CertificateAuthority server_ca{"server CA"}, client_ca{"client CA"}, other_ca{"other CA"};
  std::string server_cert, server_key, server_roots, client_roots;
  MutualTlsFiles() {
    const test::Certificate server = server_ca.issue("localhost");
    server_cert = dir.write("server.crt", server.cert_pem);
    server_key = dir.write("server.key", server.key_pem);
    server_roots = dir.write("server-ca.crt", server_ca.cert_pem());
    client_roots = dir.write("client-ca.crt", client_ca.cert_pem());
  }
  // TLS options of a client trusting the server, presenting `client` when given.
  ChannelOptions client(int port, const std::optional<test::Certificate>& client = std::nullopt,
                        const std::string& name = "client") const {
    ChannelOptions options;
    options.target = "127.0.0.1:" + std::to_string(port);
    options.tls = true;
    options.tls_ca_file = server_roots;
    options.tls_server_name = "localhost";
    options.own_connection = true;
    if (client) {
      options.tls_cert_file = dir.write(name + ".crt", client->cert_pem);
      options.tls_key_file = dir.write(name + ".key", client->key_pem);
    }
    return options;
  }
};

TEST(Server, MutualTlsAdmitsOnlyClientsOfItsClientCa) {
  MutualTlsFiles files;
  test::PipeService service;
  ServerOptions options = loopback_options();
  options.tls_cert_file = files.server_cert;
  options.tls_key_file = files.server_key;
  options.tls_client_ca_file = files.client_roots;
  ServerRunner server(options);
  server.add_service(&service, test::Pipe::service_full_name());
  server.start();
  const int port = server.port();

  const test::Certificate trusted = files.client_ca.issue("reconstruction-0");
  EXPECT_TRUE(ping(*make_channel(files.client(port, trusted, "trusted"))).ok());

  // Refused at the handshake: no certificate, one of another CA, one of the server's own CA
  // (it signs servers, not clients), no TLS at all.
  const auto expect_refused = [&](const ChannelOptions& client, const char* what) {
    const grpc::Status status = ping(*make_channel(client));
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << what << ": " << status.error_message();
  };
  expect_refused(files.client(port), "no client certificate");
  expect_refused(files.client(port, files.other_ca.issue("intruder"), "intruder"), "another CA");
  expect_refused(files.client(port, files.server_ca.issue("server-signed"), "server-signed"), "the server CA");
  ChannelOptions plaintext;
  plaintext.target = "127.0.0.1:" + std::to_string(port);
  plaintext.own_connection = true;
  expect_refused(plaintext, "plaintext");

  // The server went on serving: a trusted client still gets through, on a new connection too.
  EXPECT_TRUE(ping(*make_channel(files.client(port, trusted, "trusted-again"))).ok());
  EXPECT_TRUE(ping(*make_channel(files.client(port, files.client_ca.issue("gateway-1"), "second"))).ok());
  server.shutdown();
}

TEST(Server, ClientCertificatesAreOptionalWithoutAClientCa) {
  // A TLS server without --tls-client-ca accepts a client that presents a certificate anyway.
  MutualTlsFiles files;
  test::PipeService service;
  ServerOptions options = loopback_options();
  options.tls_cert_file = files.server_cert;
  options.tls_key_file = files.server_key;
  ServerRunner server(options);
  server.add_service(&service, test::Pipe::service_full_name());
  server.start();
  EXPECT_TRUE(ping(*make_channel(files.client(server.port()))).ok());
  EXPECT_TRUE(ping(*make_channel(files.client(server.port(), files.other_ca.issue("any"), "any"))).ok());
}

TEST(Server, BadMutualTlsOptionsAreInvalidArguments) {
  MutualTlsFiles files;
  const auto start_error = [](ServerOptions options) -> std::string {
    ServerRunner server(std::move(options));
    try {
      server.start();
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << e.what();
      return e.what();
    }
    return "started";
  };
  ServerOptions base = loopback_options();
  base.tls_cert_file = files.server_cert;
  base.tls_key_file = files.server_key;

  ServerOptions without_tls = loopback_options();
  without_tls.tls_client_ca_file = files.client_roots;
  EXPECT_NE(start_error(without_tls).find("need the server's own TLS certificate"), std::string::npos);
  ServerOptions missing = base;
  missing.tls_client_ca_file = files.dir.path() + "/missing.pem";
  EXPECT_EQ(start_error(missing), "--tls-client-ca: cannot read '" + missing.tls_client_ca_file + "'");
  ServerOptions not_pem = base;
  not_pem.tls_client_ca_file = files.dir.write("not.pem", "just text\n");
  EXPECT_EQ(start_error(not_pem), "--tls-client-ca: '" + not_pem.tls_client_ca_file + "' holds no PEM certificate");
  ServerOptions key_as_ca = base;
  key_as_ca.tls_client_ca_file = files.server_key;
  EXPECT_NE(start_error(key_as_ca).find("holds no PEM certificate"), std::string::npos);
  // The server's own pair is checked as well: a key that is not the certificate's.
  ServerOptions wrong_key = base;
  wrong_key.tls_key_file = files.dir.write("other.key", files.other_ca.issue("x").key_pem);
  EXPECT_NE(start_error(wrong_key).find("is not the key of the certificate"), std::string::npos);
}

TEST(Server, MessageSizeLimit) {
  test::PipeService service;
  ServerOptions options = loopback_options();
  options.max_message_bytes = 1 << 20;
  ServerRunner server(options);
  server.add_service(&service, test::Pipe::service_full_name());
  server.start();
  auto channel = plain_channel(server.port());
  EXPECT_TRUE(ping(*channel, std::string(512 << 10, 'x')).ok());
  EXPECT_EQ(ping(*channel, std::string(2 << 20, 'x')).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
}

TEST(Server, BusyPortIsAnError) {
  test::PipeService service;
  ServerRunner first(loopback_options());
  first.add_service(&service, test::Pipe::service_full_name());
  first.start();
  ServerOptions options = loopback_options();
  options.listen = "127.0.0.1:" + std::to_string(first.port());
  ServerRunner second(options);
  try {
    second.start();
    FAIL() << "two servers on one port";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnavailable);
  }
}

TEST(Server, BadOptionsAreInvalidArguments) {
  const auto start_with = [](ServerOptions options) {
    ServerRunner server(std::move(options));
    try {
      server.start();
    } catch (const Error& e) {
      return e.code();
    }
    return ErrorCode::kInternal;
  };
  ServerOptions no_port = loopback_options();
  no_port.listen = "localhost";
  EXPECT_EQ(start_with(no_port), ErrorCode::kInvalidArgument);
  ServerOptions cert_only = loopback_options();
  cert_only.tls_cert_file = "/etc/hostname";
  EXPECT_EQ(start_with(cert_only), ErrorCode::kInvalidArgument);
  ServerOptions missing_files = loopback_options();
  missing_files.tls_cert_file = "/no/such/cert.pem";
  missing_files.tls_key_file = "/no/such/key.pem";
  EXPECT_EQ(start_with(missing_files), ErrorCode::kInvalidArgument);
  ServerOptions zero_limit = loopback_options();
  zero_limit.max_message_bytes = 0;
  EXPECT_EQ(start_with(zero_limit), ErrorCode::kInvalidArgument);
}

TEST(Server, ShutdownBeforeStartAndTwice) {
  ServerRunner never_started(loopback_options());
  never_started.shutdown();
  never_started.wait();
  test::PipeService service;
  ServerRunner server(loopback_options());
  server.add_service(&service, test::Pipe::service_full_name());
  server.start();
  std::thread a([&] { server.shutdown(); });
  std::thread b([&] { server.shutdown(); });
  a.join();
  b.join();
  EXPECT_THROW(server.start(), Error);
}

TEST(Server, RunUntilSignalReturnsOnShutdownFromAnotherThread) {
  test::PipeService service;
  ServerRunner server(loopback_options());
  server.add_service(&service, test::Pipe::service_full_name());
  server.start();
  std::thread stopper([&] {
    std::this_thread::sleep_for(100ms);
    server.shutdown();
  });
  EXPECT_EQ(server.run_until_signal(), 0);
  stopper.join();
}

// The test server binary: flags from the environment, health, metrics, SIGTERM drain.
TEST(ServerProcess, DrainsOnSigterm) {
  test::Subprocess process({RPC_TEST_SERVER, "--metrics-listen", "127.0.0.1:0"},
                           {"SLAMCAST_LISTEN=127.0.0.1:0", "SLAMCAST_LOG_LEVEL=warn", "SLAMCAST_DRAIN_TIMEOUT=5s"});
  // Both lines, in either order.
  std::string listening, metrics;
  for (int i = 0; i < 2; ++i) {
    const auto line = process.read_line();
    ASSERT_TRUE(line.has_value()) << process.output();
    if (line->rfind("listening on ", 0) == 0) listening = line->substr(13);
    if (line->rfind("metrics on ", 0) == 0) metrics = line->substr(11);
  }
  ASSERT_FALSE(listening.empty()) << process.output();
  ASSERT_FALSE(metrics.empty()) << process.output();
  const HostPort grpc_address = parse_host_port(listening);
  const HostPort metrics_address = parse_host_port(metrics);
  EXPECT_EQ(grpc_address.host, "127.0.0.1");
  EXPECT_GT(grpc_address.port, 0);
  EXPECT_GT(metrics_address.port, 0);

  auto channel = plain_channel(grpc_address.port);
  HealthCheckResponse health;
  ASSERT_TRUE(health_check(*channel, "slamcast.test.Pipe", &health).ok());
  EXPECT_EQ(health.status(), HealthCheckResponse::SERVING);

  auto stub = test::Pipe::NewStub(channel);
  auto stream = std::make_shared<test::PipeClient>();
  stream->open(*stub);
  ASSERT_EQ(stream->send(test::command(test::Chunk::ECHO, 0, 0, 7)), SendResult::kQueued);
  ASSERT_TRUE(stream->wait_received(1));
  const auto scraped = test::http_get("127.0.0.1", metrics_address.port, "/metrics");
  EXPECT_EQ(test::prometheus_value(scraped.body, "slamcast_test_streams_total"), 1) << scraped.body;

  process.signal(SIGTERM);
  const grpc::Status status = stream->wait();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(status.error_message(), "server shutting down");
  EXPECT_EQ(process.wait(), 0);
  EXPECT_EQ(process.wait_for_line("stopped after signal "), std::to_string(SIGTERM));
}

TEST(ServerProcess, HelpAndUsageErrors) {
  const test::CommandResult help = test::run_command({RPC_TEST_SERVER, "--help"});
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("SLAMCAST_METRICS_LISTEN"), std::string::npos) << help.out;
  const test::CommandResult bad = test::run_command({RPC_TEST_SERVER, "--log-level", "loud"});
  EXPECT_NE(bad.exit_code, 0);
  const test::CommandResult busy = test::run_command({RPC_TEST_SERVER, "--listen", "256.0.0.1:1"});
  EXPECT_EQ(busy.exit_code, 1) << "a bind failure is a clean exit 1";
}

// --tls-client-ca (here through its variable) is checked before the server starts: a path
// that does not exist or a file that is no PEM certificate exits non-zero with the reason.
TEST(ServerProcess, BadClientCaStopsTheServerAtStart) {
  test::TempDir dir;
  const test::Certificate cert = test::make_self_signed_certificate();
  const std::string server_cert = dir.write("server.crt", cert.cert_pem);
  const std::string server_key = dir.write("server.key", cert.key_pem);
  const std::string missing = dir.path() + "/no-such-ca.pem";
  const std::string garbage = dir.write("garbage.pem", "-----BEGIN CERTIFICATE-----\nnot base64\n");
  for (const auto& [ca, reason] : {std::pair{missing, "cannot read '" + missing + "'"},
                                   std::pair{garbage, "'" + garbage + "' holds a PEM certificate that does not parse"}}) {
    // stderr into the captured stdout; the server must never get to "listening on".
    const test::CommandResult result = test::run_command(
        {"/bin/sh", "-c", std::string(RPC_TEST_SERVER) + " 2>&1"},
        {"SLAMCAST_TLS_CERT=" + server_cert, "SLAMCAST_TLS_KEY=" + server_key, "SLAMCAST_TLS_CLIENT_CA=" + ca});
    EXPECT_NE(result.exit_code, 0) << result.out;
    EXPECT_NE(result.out.find("--tls-client-ca"), std::string::npos) << result.out;
    EXPECT_NE(result.out.find(reason), std::string::npos) << result.out;
    EXPECT_EQ(result.out.find("listening on"), std::string::npos) << result.out;
  }
  // A good client CA (the self-signed certificate signs itself): the server starts and admits
  // only a client presenting that certificate.
  test::Subprocess good({RPC_TEST_SERVER}, {"SLAMCAST_LOG_LEVEL=warn", "SLAMCAST_TLS_CERT=" + server_cert,
                                            "SLAMCAST_TLS_KEY=" + server_key, "SLAMCAST_TLS_CLIENT_CA=" + server_cert});
  const auto listening = good.wait_for_line("listening on ");
  ASSERT_TRUE(listening.has_value()) << good.output();
  ChannelOptions client;
  client.target = *listening;
  client.tls = true;
  client.tls_ca_file = server_cert;
  client.tls_server_name = "localhost";
  client.own_connection = true;
  EXPECT_EQ(ping(*make_channel(client)).error_code(), grpc::StatusCode::UNAVAILABLE);
  client.tls_cert_file = server_cert;
  client.tls_key_file = server_key;
  EXPECT_TRUE(ping(*make_channel(client)).ok());
  good.signal(SIGTERM);
  EXPECT_EQ(good.wait(), 0);
}

}  // namespace
}  // namespace slamcast::rpc
