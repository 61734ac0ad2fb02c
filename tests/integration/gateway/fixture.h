#pragma once
// Shared pieces of the gateway tests: tokens, an in-process gateway on a loopback port, and
// synchronous Explore / Capture clients (real gRPC streams).

#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/channel.h>
#include <grpcpp/client_context.h>
#include <grpcpp/support/sync_stream.h>

#include "slamcast/gateway/gateway.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/metrics.h"
#include "slamcast/rpc/server.h"
#include "slamcast/v1/capture.grpc.pb.h"
#include "slamcast/v1/explore.grpc.pb.h"

namespace slamcast::test {

// The secret every test gateway uses, and tokens signed with it.
const rpc::TokenSecret& test_secret();
std::string token(const std::string& scene, rpc::Role role, std::chrono::seconds ttl = std::chrono::hours(1),
                  rpc::Clock::time_point issued = rpc::Clock::now(), const rpc::TokenSecret& secret = test_secret());

// A gateway in this process, on 127.0.0.1:0.
class GatewayUnderTest {
 public:
  explicit GatewayUnderTest(gateway::GatewayOptions options, rpc::ServerOptions server = {});
  ~GatewayUnderTest();

  static gateway::GatewayOptions options(const std::string& model_servers, const std::string& reconstructions = "");

  const std::string& address() const { return server_->address(); }
  rpc::ServerRunner& server() { return *server_; }
  gateway::Gateway& gateway() { return *gateway_; }
  // A series of this gateway's metrics (labels as in the text format); 0 when absent.
  double metric(const std::string& name, const std::string& labels = "") const;

 private:
  rpc::Metrics metrics_;
  std::unique_ptr<gateway::Gateway> gateway_;
  std::unique_ptr<rpc::ServerRunner> server_;
};

std::shared_ptr<grpc::Channel> channel_to(const std::string& address);

// One Explore stream, driven synchronously.
class Viewer {
 public:
  // `token` empty: no authorization metadata.
  Viewer(const std::shared_ptr<grpc::Channel>& channel, const std::string& token);
  ~Viewer();

  bool write(const v1::ExploreRequest& request);
  bool hello(const std::string& scene, const std::string& session_id = "", const std::string& client_name = "viewer");
  // The next message, nullopt when the stream ended.
  std::optional<v1::ExploreResponse> read();
  // hello() and read() a Welcome; nullopt when the stream ended instead.
  std::optional<v1::Welcome> join(const std::string& scene, const std::string& session_id = "");
  // One BlockRequest and its batch.
  std::optional<v1::McBlockBatch> request(uint32_t max_blocks);
  // Half-closes, reads what is left and returns the status.
  grpc::Status finish();
  void cancel() { context_.TryCancel(); }

 private:
  grpc::ClientContext context_;
  std::unique_ptr<v1::Explore::Stub> stub_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::ExploreRequest, v1::ExploreResponse>> stream_;
  uint64_t next_request_ = 1;
  bool finished_ = false;
};

// One Capture stream, driven synchronously.
class Camera {
 public:
  Camera(const std::shared_ptr<grpc::Channel>& channel, const std::string& token);
  ~Camera();

  bool write(const v1::CaptureRequest& request);
  bool hello(const std::string& scene, const std::string& device_name = "camera");
  std::optional<v1::CaptureResponse> read();
  grpc::Status finish();
  void cancel() { context_.TryCancel(); }

 private:
  grpc::ClientContext context_;
  std::unique_ptr<v1::Capture::Stub> stub_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::CaptureRequest, v1::CaptureResponse>> stream_;
  bool finished_ = false;
};

// Polls `condition` for up to `timeout`.
template <class Condition>
bool eventually(Condition condition, std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (condition()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return condition();
}

}  // namespace slamcast::test
