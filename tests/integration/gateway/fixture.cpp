#include "fixture.h"

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>
#include <gtest/gtest.h>
#include <prometheus/text_serializer.h>
#include <spdlog/spdlog.h>

#include "test_support.h"

namespace slamcast::test {
namespace {

// The servers of a test log their starts and drains at info level; only problems matter here.
class QuietLogs : public testing::Environment {
 public:
  void SetUp() override { spdlog::set_level(spdlog::level::warn); }
};
const auto* const quiet_logs = testing::AddGlobalTestEnvironment(new QuietLogs);

}  // namespace

const rpc::TokenSecret& test_secret() {
  static const rpc::TokenSecret secret(std::string(48, 's'));
  return secret;
}

std::string token(const std::string& scene, rpc::Role role, std::chrono::seconds ttl, rpc::Clock::time_point issued,
                  const rpc::TokenSecret& secret) {
  return rpc::mint_token(secret, rpc::make_claims(scene, role, ttl, issued));
}

GatewayUnderTest::GatewayUnderTest(gateway::GatewayOptions options, rpc::ServerOptions server) {
  server.listen = "127.0.0.1:0";
  server.announce = false;
  gateway_ = std::make_unique<gateway::Gateway>(std::move(options), metrics_);
  server_ = std::make_unique<rpc::ServerRunner>(server);
  gateway_->add_to(*server_);
  server_->start();
  gateway_->report_health(*server_);
}

GatewayUnderTest::~GatewayUnderTest() {
  server_->shutdown();
  server_.reset();
}

gateway::GatewayOptions GatewayUnderTest::options(const std::string& model_servers, const std::string& reconstructions) {
  gateway::GatewayOptions options;
  options.model_server = model_servers;
  options.reconstruction = reconstructions;
  options.token_secret = std::make_shared<const rpc::TokenSecret>(test_secret());
  options.max_requests_per_second = 0;
  return options;
}

double GatewayUnderTest::metric(const std::string& name, const std::string& labels) const {
  const std::string text = prometheus::TextSerializer().Serialize(metrics_.registry()->Collect());
  return prometheus_value(text, name, labels).value_or(0);
}

std::shared_ptr<grpc::Channel> channel_to(const std::string& address) {
  rpc::ChannelOptions options;
  options.target = address;
  return rpc::make_channel(options);
}

// ---------------------------------------------------------------------------------------------

Viewer::Viewer(const std::shared_ptr<grpc::Channel>& channel, const std::string& token)
    : stub_(v1::Explore::NewStub(channel)) {
  if (!token.empty()) rpc::add_bearer_token(context_, token);
  context_.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  stream_ = stub_->Stream(&context_);
}

Viewer::~Viewer() {
  if (!finished_) {
    context_.TryCancel();
    stream_->Finish();
  }
}

bool Viewer::write(const v1::ExploreRequest& request) { return stream_->Write(request); }

bool Viewer::hello(const std::string& scene, const std::string& session_id, const std::string& client_name) {
  v1::ExploreRequest request;
  request.mutable_hello()->set_scene_id(scene);
  request.mutable_hello()->set_session_id(session_id);
  request.mutable_hello()->set_client_name(client_name);
  return write(request);
}

std::optional<v1::ExploreResponse> Viewer::read() {
  v1::ExploreResponse response;
  if (!stream_->Read(&response)) return std::nullopt;
  return response;
}

std::optional<v1::Welcome> Viewer::join(const std::string& scene, const std::string& session_id) {
  hello(scene, session_id);
  auto response = read();
  if (!response || !response->has_welcome()) return std::nullopt;
  return response->welcome();
}

std::optional<v1::McBlockBatch> Viewer::request(uint32_t max_blocks) {
  v1::ExploreRequest request;
  request.mutable_block_request()->set_request_id(next_request_++);
  request.mutable_block_request()->set_max_blocks(max_blocks);
  if (!write(request)) return std::nullopt;
  auto response = read();
  if (!response || !response->has_blocks()) return std::nullopt;
  return response->blocks();
}

grpc::Status Viewer::finish() {
  stream_->WritesDone();
  v1::ExploreResponse ignored;
  while (stream_->Read(&ignored)) {
  }
  finished_ = true;
  return stream_->Finish();
}

// ---------------------------------------------------------------------------------------------

Camera::Camera(const std::shared_ptr<grpc::Channel>& channel, const std::string& token)
    : stub_(v1::Capture::NewStub(channel)) {
  if (!token.empty()) rpc::add_bearer_token(context_, token);
  context_.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  stream_ = stub_->Stream(&context_);
}

Camera::~Camera() {
  if (!finished_) {
    context_.TryCancel();
    stream_->Finish();
  }
}

bool Camera::write(const v1::CaptureRequest& request) { return stream_->Write(request); }

bool Camera::hello(const std::string& scene, const std::string& device_name) {
  v1::CaptureRequest request;
  auto* hello = request.mutable_hello();
  hello->set_scene_id(scene);
  hello->set_device_name(device_name);
  hello->mutable_depth_intrinsics()->set_width(640);
  hello->mutable_depth_intrinsics()->set_height(480);
  hello->set_depth_scale(1000);
  return write(request);
}

std::optional<v1::CaptureResponse> Camera::read() {
  v1::CaptureResponse response;
  if (!stream_->Read(&response)) return std::nullopt;
  return response;
}

grpc::Status Camera::finish() {
  stream_->WritesDone();
  v1::CaptureResponse ignored;
  while (stream_->Read(&ignored)) {
  }
  finished_ = true;
  return stream_->Finish();
}

}  // namespace slamcast::test
