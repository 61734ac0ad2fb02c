#include <gtest/gtest.h>

#include "pipe_service.h"
#include "slamcast/core/error.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/server.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

using namespace std::chrono_literals;

TEST(Backoff, GrowsToTheCapWithinTheJitter) {
  Backoff backoff({100ms, 2s, 2.0, 0.2}, 42);
  const double expected[] = {100, 200, 400, 800, 1600, 2000, 2000, 2000};
  for (double base : expected) {
    const auto delay = backoff.next();
    EXPECT_GE(delay.count(), static_cast<long long>(base * 0.8) - 1) << base;
    EXPECT_LE(delay.count(), 2000) << base;
    EXPECT_LE(delay.count(), static_cast<long long>(base * 1.2) + 1) << base;
  }
  EXPECT_EQ(backoff.attempts(), 8);
  backoff.reset();
  EXPECT_LE(backoff.next().count(), 121);
}

TEST(Backoff, JitterSpreadsClients) {
  Backoff a({1000ms, 10s, 2.0, 0.2}, 1), b({1000ms, 10s, 2.0, 0.2}, 2);
  int differ = 0;
  for (int i = 0; i < 5; ++i) differ += a.next() != b.next();
  EXPECT_GT(differ, 0);
  Backoff exact({50ms, 50ms, 1.0, 0.0}, 3);
  for (int i = 0; i < 5; ++i) EXPECT_EQ(exact.next(), 50ms);
}

TEST(Backoff, RejectsNonsense) {
  EXPECT_THROW(Backoff({0ms, 1s, 2.0, 0.1}), Error);
  EXPECT_THROW(Backoff({2s, 1s, 2.0, 0.1}), Error);
  EXPECT_THROW(Backoff({1s, 2s, 0.5, 0.1}), Error);
  EXPECT_THROW(Backoff({1s, 2s, 2.0, 1.0}), Error);
}

TEST(Channel, Errors) {
  EXPECT_THROW(make_channel(ChannelOptions{}), Error);
  ChannelOptions missing_ca;
  missing_ca.target = "127.0.0.1:1";
  missing_ca.tls = true;
  missing_ca.tls_ca_file = "/no/such/ca.pem";
  EXPECT_THROW(make_channel(missing_ca), Error);
}

TEST(Channel, ClientCertificateErrors) {
  test::TempDir dir;
  const test::CertificateAuthority ca;
  const test::Certificate mine = ca.issue("client");
  ChannelOptions good;
  good.target = "127.0.0.1:1";
  good.tls = true;
  good.tls_cert_file = dir.write("client.crt", mine.cert_pem);
  good.tls_key_file = dir.write("client.key", mine.key_pem);
  EXPECT_NE(make_channel(good), nullptr);
  EXPECT_NO_THROW(ChannelMaker{good});

  const auto error_of = [](const ChannelOptions& options) -> std::string {
    try {
      make_channel(options);
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
      return e.what();
    }
    return "accepted";
  };
  ChannelOptions cert_only = good;
  cert_only.tls_key_file.clear();
  EXPECT_NE(error_of(cert_only).find("needs both"), std::string::npos);
  ChannelOptions without_tls = good;
  without_tls.tls = false;
  EXPECT_EQ(error_of(without_tls), "a client certificate needs TLS");
  ChannelOptions missing = good;
  missing.tls_cert_file = dir.path() + "/missing.crt";
  EXPECT_EQ(error_of(missing), "TLS client certificate: cannot read '" + missing.tls_cert_file + "'");
  ChannelOptions swapped = good;
  std::swap(swapped.tls_cert_file, swapped.tls_key_file);
  EXPECT_NE(error_of(swapped).find("holds no PEM certificate"), std::string::npos);
  ChannelOptions foreign_key = good;
  foreign_key.tls_key_file = dir.write("other.key", ca.issue("other").key_pem);
  EXPECT_NE(error_of(foreign_key).find("is not the key of the certificate"), std::string::npos);
  ChannelOptions not_a_ca = good;
  not_a_ca.tls_ca_file = good.tls_key_file;
  EXPECT_NE(error_of(not_a_ca).find("TLS CA file"), std::string::npos);
}

TEST(Channel, ConnectsAndReconnectsAfterARestart) {
  test::PipeService service;
  ServerOptions options;
  options.listen = "127.0.0.1:0";
  options.announce = false;
  auto server = std::make_unique<ServerRunner>(options);
  server->add_service(&service, test::Pipe::service_full_name());
  server->start();
  const int port = server->port();

  ChannelOptions channel_options;
  channel_options.target = "127.0.0.1:" + std::to_string(port);
  channel_options.initial_reconnect_backoff = 50ms;
  channel_options.max_reconnect_backoff = 200ms;
  auto channel = make_channel(channel_options);
  ASSERT_TRUE(wait_connected(*channel, 10s));
  auto stub = test::Pipe::NewStub(channel);
  const auto ping = [&] {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + 5s);
    context.set_wait_for_ready(true);
    test::Chunk request, response;
    return stub->Ping(&context, request, &response);
  };
  ASSERT_TRUE(ping().ok());

  server->shutdown();
  server.reset();
  options.listen = "127.0.0.1:" + std::to_string(port);
  server = std::make_unique<ServerRunner>(options);
  server->add_service(&service, test::Pipe::service_full_name());
  server->start();
  EXPECT_TRUE(ping().ok()) << "the channel did not come back within its backoff";
}

}  // namespace
}  // namespace slamcast::rpc
