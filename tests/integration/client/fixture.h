#pragma once
// Fixtures of the client tests: a model server on loopback (and a gateway in front of it with a
// token secret), SDK options with small requests, and the end of a capture.

#include <gtest/gtest.h>

#include "slamcast/client/explore_client.h"
#include "slamcast/gateway/gateway.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/server.h"
#include "support.h"

namespace slamcast::test {

// Ends an ingest call the way a finished capture does.
inline void end_capture(IngestClient& source, uint64_t sequence) {
  source.send_end(sequence);
  ASSERT_TRUE(source.wait_ack(sequence));
  source.writes_done();
  EXPECT_TRUE(source.wait().ok());
}

inline client::ExploreOptions small_steps(const std::string& target, const std::string& scene) {
  client::ExploreOptions options;
  options.channel.target = target;
  options.scene = scene;
  options.client_name = "sdk-test";
  // Small requests, so that a model of ~800 blocks takes many batches and cuts land mid-stream.
  options.rate.min_blocks = 8;
  options.rate.initial_blocks = 16;
  options.rate.max_blocks = 64;
  options.rate.max_rate_hz = 200;
  options.rate.idle_rate_hz = 20;
  options.backoff = {std::chrono::milliseconds(20), std::chrono::milliseconds(200), 2.0, 0.2};
  options.start_timeout = std::chrono::seconds(5);
  return options;
}

class ClientTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<model_server::ModelServer>(test_config());
    server_->start();
    channel_ = channel_to(server_->port());
  }
  std::string direct() const { return "127.0.0.1:" + std::to_string(server_->port()); }

  std::unique_ptr<model_server::ModelServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
};

class GatewayClientTest : public ClientTest {
 protected:
  void SetUp() override {
    ClientTest::SetUp();
    secret_ = std::make_shared<rpc::TokenSecret>(rpc::TokenSecret::generate());
    gateway::GatewayOptions options;
    options.model_server = direct();
    options.token_secret = secret_;
    gateway_ = std::make_unique<gateway::Gateway>(options, metrics_);
    rpc::ServerOptions server;
    server.listen = "127.0.0.1:0";
    server.announce = false;
    server.drain_timeout = std::chrono::seconds(1);
    runner_ = std::make_unique<rpc::ServerRunner>(server);
    gateway_->add_to(*runner_);
    runner_->start();
    gateway_->report_health(*runner_);
  }
  void TearDown() override {
    runner_.reset();
    gateway_.reset();
  }
  std::string token(const std::string& scene, rpc::Role role, std::chrono::seconds ttl = std::chrono::hours(1),
                    rpc::Clock::time_point issued = rpc::Clock::now()) {
    return rpc::mint_token(*secret_, rpc::make_claims(scene, role, ttl, issued));
  }
  client::ExploreOptions through_gateway(const std::string& scene, const std::string& bearer) {
    auto options = small_steps(runner_->address(), scene);
    options.channel.bearer_token = bearer;
    return options;
  }

  rpc::Metrics metrics_;
  std::shared_ptr<rpc::TokenSecret> secret_;
  std::unique_ptr<gateway::Gateway> gateway_;
  std::unique_ptr<rpc::ServerRunner> runner_;
};

}  // namespace slamcast::test
