// The gateway in this process, between real clients and real test backends on loopback ports:
// authentication, routing, relaying, limits, backend failures, backpressure, drain, health.

#include <gtest/gtest.h>

#include <condition_variable>
#include <map>
#include <set>
#include <thread>

#include <grpcpp/create_channel.h>
#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/security/credentials.h>

#include "fixture.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "slamcast/v1/admin.grpc.pb.h"
#include "slamcast/gateway/connection_pool.h"
#include "slamcast/gateway/token_bucket.h"
#include "slamcast/rpc/routing.h"
#include "test_backend.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

using namespace std::chrono_literals;
using grpc::StatusCode;
using rpc::Role;

// ---------------------------------------------------------------------------------------------
// Authentication: every failure of the token, for both services, before anything reaches a
// backend.

struct AuthCase {
  std::string name;
  std::string token;
  StatusCode code;
  std::string reason;  // auth failure metric label
};

std::vector<AuthCase> auth_cases(Role role, Role other_role) {
  const rpc::TokenSecret other_secret(std::string(40, 'x'));
  const auto now = rpc::Clock::now();
  return {
      {"no token", "", StatusCode::UNAUTHENTICATED, "missing"},
      {"malformed", "not-a-token", StatusCode::UNAUTHENTICATED, "malformed"},
      {"bad signature", token("lab", role, 1h, now, other_secret), StatusCode::UNAUTHENTICATED, "bad_signature"},
      {"expired", token("lab", role, 60s, now - 2h), StatusCode::UNAUTHENTICATED, "expired"},
      {"not yet valid", token("lab", role, 2h, now + 1h), StatusCode::UNAUTHENTICATED, "not_yet_valid"},
      {"wrong scene", token("kitchen", role), StatusCode::PERMISSION_DENIED, "wrong_scene"},
      {"wrong role", token("lab", other_role), StatusCode::PERMISSION_DENIED, "wrong_role"},
      {"admin role", token("lab", Role::kAdmin), StatusCode::PERMISSION_DENIED, "wrong_role"},
  };
}

TEST(GatewayAuth, ExploreRefusesEveryBadToken) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()));
  auto channel = channel_to(gateway.address());
  std::map<std::string, double> expected_failures;
  for (const AuthCase& c : auth_cases(Role::kExplore, Role::kCapture)) {
    SCOPED_TRACE(c.name);
    Viewer viewer(channel, c.token);
    EXPECT_FALSE(viewer.join("lab").has_value());
    const grpc::Status status = viewer.finish();
    EXPECT_EQ(status.error_code(), c.code) << status.error_message();
    expected_failures[c.reason] += 1;
  }
  for (const auto& [reason, count] : expected_failures) {
    EXPECT_EQ(gateway.metric("slamcast_gateway_auth_failures_total", "reason=\"" + reason + "\""), count) << reason;
  }
  EXPECT_EQ(backend.stats.explore_streams.load(), 0) << "a refused stream must not reach the backend";

  // The good token, and an operator's token for every scene, pass.
  for (const std::string& good : {token("lab", Role::kExplore), token("*", Role::kExplore)}) {
    Viewer viewer(channel, good);
    const auto welcome = viewer.join("lab");
    ASSERT_TRUE(welcome.has_value());
    EXPECT_FALSE(welcome->session_id().empty());
    EXPECT_TRUE(viewer.finish().ok());
  }
  EXPECT_EQ(backend.stats.explore_streams.load(), 2);
  // The backend sees the client's token (defence in depth on its side).
  std::lock_guard lock(backend.stats.mutex);
  ASSERT_EQ(backend.stats.tokens.size(), 2u);
  EXPECT_EQ(backend.stats.tokens.front().rfind("Bearer sc1.", 0), 0u);
}

TEST(GatewayAuth, CaptureRefusesEveryBadToken) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address(), backend.address()));
  auto channel = channel_to(gateway.address());
  for (const AuthCase& c : auth_cases(Role::kCapture, Role::kExplore)) {
    SCOPED_TRACE(c.name);
    Camera camera(channel, c.token);
    camera.hello("lab");
    EXPECT_FALSE(camera.read().has_value());
    const grpc::Status status = camera.finish();
    EXPECT_EQ(status.error_code(), c.code) << status.error_message();
  }
  EXPECT_EQ(gateway.metric("slamcast_gateway_auth_failures_total", "reason=\"wrong_role\""), 2);
  EXPECT_EQ(backend.stats.capture_streams.load(), 0);

  Camera camera(channel, token("lab", Role::kCapture));
  camera.hello("lab");
  const auto accepted = camera.read();
  ASSERT_TRUE(accepted.has_value());
  EXPECT_TRUE(accepted->has_accepted());
  EXPECT_TRUE(camera.finish().ok());
}

TEST(GatewayAuth, UnauthenticatedWithoutSendingAnything) {
  // A bad token ends the call at once, before the client sends its hello.
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()));
  Viewer viewer(channel_to(gateway.address()), "sc1.forged.token");
  EXPECT_FALSE(viewer.read().has_value());
  EXPECT_EQ(viewer.finish().error_code(), StatusCode::UNAUTHENTICATED);
}

TEST(GatewayAuth, MalformedHelloIsInvalidArgument) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()));
  auto channel = channel_to(gateway.address());
  {
    Viewer viewer(channel, token("*", Role::kExplore));
    v1::ExploreRequest not_a_hello;
    not_a_hello.mutable_block_request()->set_max_blocks(1);
    viewer.write(not_a_hello);
    EXPECT_EQ(viewer.finish().error_code(), StatusCode::INVALID_ARGUMENT);
  }
  {
    Viewer viewer(channel, token("*", Role::kExplore));
    viewer.hello("../etc");
    EXPECT_EQ(viewer.finish().error_code(), StatusCode::INVALID_ARGUMENT);
  }
  {
    Viewer viewer(channel, token("*", Role::kExplore));  // half-closes before any hello
    const grpc::Status status = viewer.finish();
    EXPECT_EQ(status.error_code(), StatusCode::INVALID_ARGUMENT) << status.error_message();
  }
  EXPECT_EQ(backend.stats.explore_streams.load(), 0);
}

// ---------------------------------------------------------------------------------------------
// Routing

TEST(GatewayRouting, SameSceneSameReplicaOnEveryGatewayAndSpread) {
  std::vector<std::unique_ptr<TestBackend>> backends;
  std::vector<std::string> addresses;
  for (int i = 0; i < 3; ++i) {
    backends.push_back(std::make_unique<TestBackend>(10));
    addresses.push_back(backends.back()->address());
  }
  const std::string list = addresses[0] + "," + addresses[1] + "," + addresses[2];
  const std::string reversed = addresses[2] + ", " + addresses[1] + "," + addresses[0];
  const rpc::HashRing ring(addresses);  // what the reconstruction service computes

  constexpr int kScenes = 60;
  auto route_all = [&](const std::string& backend_list) {
    // A fresh gateway each time: a restart, or another replica.
    GatewayUnderTest gateway(GatewayUnderTest::options(backend_list));
    auto channel = channel_to(gateway.address());
    std::map<std::string, std::string> owner;
    for (int s = 0; s < kScenes; ++s) {
      const std::string scene = "scene-" + std::to_string(s);
      std::vector<int> before;
      for (const auto& b : backends) before.push_back(b->stats.explore_streams.load());
      Viewer viewer(channel, token(scene, Role::kExplore));
      EXPECT_TRUE(viewer.join(scene).has_value());
      EXPECT_TRUE(viewer.finish().ok());
      int chosen = -1;
      for (size_t b = 0; b < backends.size(); ++b) {
        if (backends[b]->stats.explore_streams.load() != before[b]) chosen = static_cast<int>(b);
      }
      EXPECT_GE(chosen, 0);
      owner[scene] = chosen >= 0 ? addresses[chosen] : "";
    }
    return owner;
  };
  const auto first = route_all(list);
  const auto second = route_all(reversed);
  const auto restarted = route_all(list);
  EXPECT_EQ(first, second) << "gateways given the replicas in another order route alike";
  EXPECT_EQ(first, restarted) << "a restarted gateway routes as before";
  std::map<std::string, int> per_backend;
  for (const auto& [scene, address] : first) {
    EXPECT_EQ(address, ring.owner(scene)) << scene;
    ++per_backend[address];
  }
  ASSERT_EQ(per_backend.size(), 3u) << "every replica owns scenes";
  for (const auto& [address, count] : per_backend) EXPECT_GE(count, kScenes / 3 / 2) << address;
}

TEST(GatewayRouting, CaptureGoesToTheReconstructionReplicaOfTheScene) {
  TestBackend model_server;
  std::vector<std::unique_ptr<TestBackend>> reconstructions;
  std::string list;
  std::vector<std::string> addresses;
  for (int i = 0; i < 2; ++i) {
    reconstructions.push_back(std::make_unique<TestBackend>());
    addresses.push_back(reconstructions.back()->address());
    list += (i ? "," : "") + addresses.back();
  }
  GatewayUnderTest gateway(GatewayUnderTest::options(model_server.address(), list));
  auto channel = channel_to(gateway.address());
  const rpc::HashRing ring(addresses);
  for (int s = 0; s < 12; ++s) {
    const std::string scene = "room-" + std::to_string(s);
    Camera camera(channel, token(scene, Role::kCapture));
    camera.hello(scene);
    ASSERT_TRUE(camera.read().has_value());
    EXPECT_TRUE(camera.finish().ok());
    const size_t owner = ring.owner(scene) == addresses[0] ? 0 : 1;
    std::lock_guard lock(reconstructions[owner]->stats.mutex);
    EXPECT_EQ(reconstructions[owner]->stats.capture_scenes.back(), scene);
  }
  EXPECT_EQ(model_server.stats.capture_streams.load(), 0);
}

TEST(GatewayRouting, DnsNamesResolveToTheReplicas) {
  TestBackend backend;
  auto options = GatewayUnderTest::options("dns:///localhost:" + std::to_string(backend.port()));
  options.resolve_interval = 200ms;
  GatewayUnderTest gateway(options);
  Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
  ASSERT_TRUE(viewer.join("lab").has_value());
  EXPECT_TRUE(viewer.finish().ok());
}

TEST(GatewayRouting, UnresolvableNameIsUnavailableNotFatal) {
  auto options = GatewayUnderTest::options("dns:///no-such-replica.invalid:50052");
  options.resolve_interval = 200ms;
  GatewayUnderTest gateway(options);  // starts anyway: the replicas may come later
  Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
  EXPECT_FALSE(viewer.join("lab").has_value());
  const grpc::Status status = viewer.finish();
  EXPECT_EQ(status.error_code(), StatusCode::UNAVAILABLE) << status.error_message();
  EXPECT_EQ(gateway.metric("slamcast_gateway_backend_errors_total", "service=\"explore\""), 1);
}

// A backends file that is not there yet (a ConfigMap mounted later) is waited for like a name
// that does not resolve yet; once written, its replicas serve. A file that lists nonsense is a
// configuration error and stops the gateway at start.
TEST(GatewayRouting, BackendsFileWrittenLaterIsPickedUp) {
  TempDir dir;
  const std::string file = dir.path() + "/model-servers";
  auto options = GatewayUnderTest::options("file:" + file);
  options.resolve_interval = 100ms;
  GatewayUnderTest gateway(options);
  {
    Viewer early(channel_to(gateway.address()), token("lab", Role::kExplore));
    EXPECT_FALSE(early.join("lab").has_value());
    EXPECT_EQ(early.finish().error_code(), StatusCode::UNAVAILABLE);
  }
  TestBackend backend;
  dir.replace("model-servers", backend.address() + "\n");
  bool joined = false;
  for (int attempt = 0; attempt < 50 && !joined; ++attempt) {
    Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
    joined = viewer.join("lab").has_value();
    viewer.finish();
    if (!joined) std::this_thread::sleep_for(100ms);
  }
  EXPECT_TRUE(joined);

  dir.write("nonsense", "not an address\n");
  EXPECT_THROW(GatewayUnderTest(GatewayUnderTest::options("file:" + dir.path() + "/nonsense")), Error);
}

// ---------------------------------------------------------------------------------------------
// Relaying

TEST(GatewayRelay, ExploreSessionBitExactThroughTheGateway) {
  TestBackend backend(1000);
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()));
  Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
  const auto welcome = viewer.join("lab");
  ASSERT_TRUE(welcome.has_value());
  EXPECT_EQ(welcome->pending_blocks(), 1000u);
  std::string received;
  bool complete = false;
  for (int r = 0; r < 20 && !complete; ++r) {
    const auto batch = viewer.request(128);
    ASSERT_TRUE(batch.has_value());
    EXPECT_EQ(batch->request_id(), static_cast<uint64_t>(r + 1));
    received += batch->blocks().payload();
    complete = batch->complete();
  }
  EXPECT_TRUE(complete);
  std::string expected;
  for (uint64_t i = 0; i < 1000; ++i) expected += block_bytes("lab", i);
  EXPECT_TRUE(received == expected) << "blocks differ from the backend's";
  EXPECT_TRUE(viewer.finish().ok());
  EXPECT_GT(gateway.metric("slamcast_gateway_relayed_bytes_total", "direction=\"downstream\",service=\"explore\""),
            static_cast<double>(expected.size()));
  EXPECT_GT(gateway.metric("slamcast_gateway_relayed_bytes_total", "direction=\"upstream\",service=\"explore\""), 0);
  EXPECT_TRUE(eventually([&] { return gateway.metric("slamcast_gateway_active_streams", "service=\"explore\"") == 0; }));
}

TEST(GatewayRelay, CaptureFramesAndAcksInOrder) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address(), backend.address()));
  Camera camera(channel_to(gateway.address()), token("lab", Role::kCapture));
  camera.hello("lab");
  ASSERT_TRUE(camera.read().has_value());
  for (uint64_t f = 1; f <= 50; ++f) {
    v1::CaptureRequest frame;
    frame.mutable_frame()->set_sequence(f);
    frame.mutable_frame()->mutable_depth()->set_data(std::string(20000, static_cast<char>(f)));
    ASSERT_TRUE(camera.write(frame));
    const auto ack = camera.read();
    ASSERT_TRUE(ack.has_value());
    ASSERT_TRUE(ack->has_ack());
    EXPECT_EQ(ack->ack().sequence(), f);
  }
  v1::CaptureRequest end;
  end.mutable_end()->set_last_sequence(50);
  camera.write(end);
  const auto complete = camera.read();
  ASSERT_TRUE(complete.has_value());
  EXPECT_EQ(complete->complete().frames_received(), 50u);
  EXPECT_TRUE(camera.finish().ok());
  EXPECT_GT(gateway.metric("slamcast_gateway_relayed_bytes_total", "direction=\"upstream\",service=\"capture\""),
            50 * 20000.0);
}

TEST(GatewayRelay, BackendStatusesPassThrough) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()));
  auto channel = channel_to(gateway.address());
  {
    Viewer viewer(channel, token("missing", Role::kExplore));
    viewer.hello("missing");
    const grpc::Status status = viewer.finish();
    EXPECT_EQ(status.error_code(), StatusCode::NOT_FOUND);
    EXPECT_EQ(status.error_message(), "unknown scene 'missing'");
  }
  {
    Viewer viewer(channel, token("lab", Role::kExplore));
    viewer.hello("lab", "", "fail");
    const grpc::Status status = viewer.finish();
    EXPECT_EQ(status.error_code(), StatusCode::FAILED_PRECONDITION);
    EXPECT_EQ(status.error_message(), "scripted failure");
  }
  EXPECT_EQ(gateway.metric("slamcast_gateway_backend_errors_total", "service=\"explore\""), 2);
}

TEST(GatewayRelay, BackendDownIsUnavailable) {
  int closed_port;
  {
    TestBackend gone;
    closed_port = gone.port();
  }
  GatewayUnderTest gateway(GatewayUnderTest::options("127.0.0.1:" + std::to_string(closed_port),
                                                     "127.0.0.1:" + std::to_string(closed_port)));
  auto channel = channel_to(gateway.address());
  Viewer viewer(channel, token("lab", Role::kExplore));
  EXPECT_FALSE(viewer.join("lab").has_value());
  const grpc::Status status = viewer.finish();
  EXPECT_EQ(status.error_code(), StatusCode::UNAVAILABLE) << status.error_message();
  Camera camera(channel, token("lab", Role::kCapture));
  camera.hello("lab");
  EXPECT_EQ(camera.finish().error_code(), StatusCode::UNAVAILABLE);
  EXPECT_EQ(gateway.metric("slamcast_gateway_backend_errors_total", "service=\"explore\""), 1);
  EXPECT_EQ(gateway.metric("slamcast_gateway_backend_errors_total", "service=\"capture\""), 1);
}

TEST(GatewayRelay, BackendGoingAwayMidStreamIsUnavailable) {
  auto backend = std::make_unique<TestBackend>();
  GatewayUnderTest gateway(GatewayUnderTest::options(backend->address()));
  Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
  ASSERT_TRUE(viewer.join("lab").has_value());
  ASSERT_TRUE(viewer.request(10).has_value());
  backend->stop();
  EXPECT_FALSE(viewer.request(10).has_value());
  EXPECT_EQ(viewer.finish().error_code(), StatusCode::UNAVAILABLE);
}

TEST(GatewayRelay, ClientCancelReachesTheBackend) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()));
  {
    Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
    ASSERT_TRUE(viewer.join("lab").has_value());
    viewer.cancel();
  }
  EXPECT_TRUE(eventually([&] { return backend.stats.cancelled.load() == 1 && backend.stats.done.load() == 1; }))
      << backend.stats.cancelled.load() << " " << backend.stats.done.load() << " " << gateway.gateway().open_streams();
  EXPECT_TRUE(eventually([&] { return gateway.gateway().open_streams() == 0; }));
  // The backend call goes with its client stream (the gateway's destructor waits for that).
  EXPECT_TRUE(eventually([&] { return gateway.gateway().backend_calls() == 0; }));
  EXPECT_EQ(gateway.metric("slamcast_gateway_backend_errors_total", "service=\"explore\""), 0);
}

// ---------------------------------------------------------------------------------------------
// Limits

TEST(GatewayLimits, OversizedMessageIsResourceExhausted) {
  TestBackend backend;
  rpc::ServerOptions server;
  server.max_message_bytes = 64 << 10;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address(), backend.address()), server);
  auto channel = channel_to(gateway.address());
  {
    Viewer viewer(channel, token("lab", Role::kExplore));
    ASSERT_TRUE(viewer.join("lab").has_value());
    ASSERT_TRUE(viewer.request(1).has_value());  // a normal message still passes
    v1::ExploreRequest big;
    big.mutable_hello()->set_client_name(std::string(100 << 10, 'n'));
    viewer.write(big);
    EXPECT_EQ(viewer.finish().error_code(), StatusCode::RESOURCE_EXHAUSTED);
  }
  {
    Camera camera(channel, token("lab", Role::kCapture));
    camera.hello("lab");
    ASSERT_TRUE(camera.read().has_value());
    v1::CaptureRequest frame;
    frame.mutable_frame()->set_sequence(1);
    frame.mutable_frame()->mutable_depth()->set_data(std::string(100 << 10, 'd'));
    camera.write(frame);
    EXPECT_EQ(camera.finish().error_code(), StatusCode::RESOURCE_EXHAUSTED);
  }
  EXPECT_EQ(backend.stats.messages.load(), 1) << "only the small request reached the backend";
}

TEST(GatewayLimits, RequestFloodIsResourceExhausted) {
  TestBackend backend;
  auto options = GatewayUnderTest::options(backend.address(), backend.address());
  options.max_requests_per_second = 20;
  GatewayUnderTest gateway(options);
  auto channel = channel_to(gateway.address());
  {
    // Within the limit: 15 requests (under the one-second burst of 20).
    Viewer viewer(channel, token("lab", Role::kExplore));
    ASSERT_TRUE(viewer.join("lab").has_value());
    for (int r = 0; r < 15; ++r) ASSERT_TRUE(viewer.request(1).has_value());
    EXPECT_TRUE(viewer.finish().ok());
  }
  const int before = backend.stats.messages.load();
  {
    Viewer viewer(channel, token("lab", Role::kExplore));
    ASSERT_TRUE(viewer.join("lab").has_value());
    v1::ExploreRequest pose;
    pose.mutable_pose()->set_timestamp(1);
    for (int m = 0; m < 200 && viewer.write(pose); ++m) {
    }
    const grpc::Status status = viewer.finish();
    EXPECT_EQ(status.error_code(), StatusCode::RESOURCE_EXHAUSTED) << status.error_message();
  }
  EXPECT_TRUE(eventually([&] { return backend.stats.done.load() == 2; }));
  EXPECT_LE(backend.stats.messages.load() - before, 22) << "the flood was cut at the limit";
  {
    Camera camera(channel, token("lab", Role::kCapture));
    camera.hello("lab");
    ASSERT_TRUE(camera.read().has_value());
    v1::CaptureRequest frame;
    for (uint64_t f = 1; f <= 200; ++f) {
      frame.mutable_frame()->set_sequence(f);
      if (!camera.write(frame)) break;
    }
    EXPECT_EQ(camera.finish().error_code(), StatusCode::RESOURCE_EXHAUSTED);
  }
}

TEST(TokenBucket, AllowsTheRateWithOneSecondOfBurst) {
  const auto t0 = gateway::TokenBucket::Clock::now();
  gateway::TokenBucket bucket(10, 0, t0);
  int taken = 0;
  while (bucket.take(t0)) ++taken;
  EXPECT_EQ(taken, 10);
  EXPECT_FALSE(bucket.take(t0 + 50ms));
  EXPECT_TRUE(bucket.take(t0 + 100ms));
  EXPECT_FALSE(bucket.take(t0 + 100ms));
  int later = 0;
  while (bucket.take(t0 + 60s)) ++later;
  EXPECT_EQ(later, 10) << "idle time fills the bucket only up to its burst";
  gateway::TokenBucket unlimited(0);
  for (int i = 0; i < 1000; ++i) ASSERT_TRUE(unlimited.take());
}

TEST(ConnectionPool, SpreadsStreamsOverConnectionsAndReusesThem) {
  TestBackend backend;
  gateway::ConnectionPool::Options options;
  options.streams_per_connection = 2;
  options.max_connections = 3;
  gateway::ConnectionPool pool(backend.address(), options);
  std::vector<std::shared_ptr<grpc::Channel>> leases;
  for (int i = 0; i < 6; ++i) leases.push_back(pool.lease());
  EXPECT_EQ(pool.connections(), 3u);
  EXPECT_EQ(pool.leased(), 6);
  std::set<grpc::Channel*> distinct;
  for (const auto& lease : leases) distinct.insert(lease.get());
  EXPECT_EQ(distinct.size(), 3u);
  leases.push_back(pool.lease());  // over the cap: shares a connection
  EXPECT_EQ(pool.connections(), 3u);
  leases.clear();
  EXPECT_EQ(pool.leased(), 0);
  auto again = pool.lease();
  EXPECT_EQ(pool.connections(), 3u) << "released connections are reused";
  // Every connection reaches the backend on its own TCP connection.
  std::vector<std::unique_ptr<Viewer>> viewers;
  for (int i = 0; i < 3; ++i) {
    viewers.push_back(std::make_unique<Viewer>(pool.lease(), ""));
    ASSERT_TRUE(viewers.back()->join("lab").has_value());
  }
  std::lock_guard lock(backend.stats.mutex);
  const std::set<std::string> peers(backend.stats.peers.begin(), backend.stats.peers.end());
  EXPECT_EQ(peers.size(), 3u);
}

// ---------------------------------------------------------------------------------------------
// Backpressure: a client that stops reading (or a backend that stops reading) holds the other
// side back instead of making the gateway buffer.

TEST(GatewayBackpressure, SlowViewerStallsTheBackend) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()));
  Viewer viewer(channel_to(gateway.address()), token("lab", Role::kExplore));
  viewer.hello("lab", "", "flood:65536");
  ASSERT_TRUE(viewer.read().has_value());  // the Welcome; then the viewer stops reading
  std::this_thread::sleep_for(1500ms);
  const size_t stalled = backend.stats.flood_bytes.load();
  std::this_thread::sleep_for(500ms);
  EXPECT_EQ(backend.stats.flood_bytes.load(), stalled) << "the backend is held back";
  // What is in flight: the viewer's and the gateway's HTTP/2 windows, the gateway's queue of
  // 1 MiB and the backend's queue. Unbounded buffering would have passed gigabytes by now.
  EXPECT_LT(stalled, size_t{32} << 20);
  RecordProperty("stalled_after_bytes", std::to_string(stalled));
  // Everything arrives, in order, once the viewer reads again.
  uint64_t expected = 1;
  for (int m = 0; m < 500; ++m) {
    const auto response = viewer.read();
    ASSERT_TRUE(response.has_value());
    ASSERT_EQ(response->blocks().request_id(), expected++);
  }
  EXPECT_GT(backend.stats.flood_bytes.load(), stalled) << "reading resumed the flow";
}

TEST(GatewayBackpressure, StalledBackendHoldsTheCameraBack) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address(), backend.address()));
  Camera camera(channel_to(gateway.address()), token("lab", Role::kCapture));
  camera.hello("lab", "stall");
  ASSERT_TRUE(camera.read().has_value());
  std::atomic<size_t> written{0};
  std::thread writer([&] {
    v1::CaptureRequest frame;
    frame.mutable_frame()->mutable_depth()->set_data(std::string(64 << 10, 'd'));
    for (uint64_t f = 1; f < 100000; ++f) {
      frame.mutable_frame()->set_sequence(f);
      if (!camera.write(frame)) return;  // the cancel below ends the blocked write
      written += 64 << 10;
    }
  });
  std::this_thread::sleep_for(1500ms);
  const size_t stalled = written.load();
  std::this_thread::sleep_for(500ms);
  EXPECT_EQ(written.load(), stalled) << "the camera's writes are held back";
  EXPECT_LT(stalled, size_t{32} << 20);
  RecordProperty("stalled_after_bytes", std::to_string(stalled));
  camera.cancel();
  writer.join();
}

// ---------------------------------------------------------------------------------------------
// Admin

grpc::Status get_scene(const std::string& address, const std::string& bearer, const std::string& scene,
                       v1::SceneInfo* info) {
  auto stub = v1::Admin::NewStub(channel_to(address));
  grpc::ClientContext context;
  if (!bearer.empty()) rpc::add_bearer_token(context, bearer);
  context.set_deadline(std::chrono::system_clock::now() + 10s);
  v1::GetSceneRequest request;
  request.set_scene_id(scene);
  return stub->GetScene(&context, request, info);
}

grpc::Status list_scenes(const std::string& address, const std::string& bearer, std::vector<std::string>* scenes) {
  auto stub = v1::Admin::NewStub(channel_to(address));
  grpc::ClientContext context;
  if (!bearer.empty()) rpc::add_bearer_token(context, bearer);
  context.set_deadline(std::chrono::system_clock::now() + 10s);
  v1::ListScenesResponse response;
  const grpc::Status status = stub->ListScenes(&context, v1::ListScenesRequest(), &response);
  for (const auto& scene : response.scenes()) scenes->push_back(scene.scene_id());
  return status;
}

TEST(GatewayAdmin, AdminTokensOnlyRoutedLikeTheirScene) {
  std::vector<std::unique_ptr<TestBackend>> backends;
  std::string list;
  for (int i = 0; i < 3; ++i) {
    backends.push_back(std::make_unique<TestBackend>(250));
    list += (i ? "," : "") + backends.back()->address();
  }
  GatewayUnderTest gateway(GatewayUnderTest::options(list));
  auto channel = channel_to(gateway.address());
  const std::vector<std::string> scenes = {"alpha", "beta", "gamma", "delta", "epsilon", "zeta"};
  for (const auto& scene : scenes) {  // sessions make the scenes known to their owners
    Viewer viewer(channel, token(scene, Role::kExplore));
    ASSERT_TRUE(viewer.join(scene).has_value());
    EXPECT_TRUE(viewer.finish().ok());
  }

  v1::SceneInfo info;
  grpc::Status status = get_scene(gateway.address(), token("beta", Role::kAdmin), "beta", &info);
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(info.scene_id(), "beta");
  EXPECT_EQ(info.tsdf_blocks(), 250u);
  EXPECT_EQ(get_scene(gateway.address(), token("beta", Role::kExplore), "beta", &info).error_code(),
            StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(get_scene(gateway.address(), token("alpha", Role::kAdmin), "beta", &info).error_code(),
            StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(get_scene(gateway.address(), "", "beta", &info).error_code(), StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(get_scene(gateway.address(), token("*", Role::kAdmin), "unknown", &info).error_code(),
            StatusCode::NOT_FOUND);

  // ExportScene streams through, in order.
  {
    auto stub = v1::Admin::NewStub(channel);
    grpc::ClientContext context;
    rpc::add_bearer_token(context, token("*", Role::kAdmin));
    v1::ExportSceneRequest request;
    request.set_scene_id("gamma");
    request.set_max_blocks_per_batch(64);
    auto reader = stub->ExportScene(&context, request);
    v1::BlockBatch batch;
    std::string payload;
    int batches = 0;
    while (reader->Read(&batch)) {
      payload += batch.payload();
      ++batches;
    }
    ASSERT_TRUE(reader->Finish().ok());
    EXPECT_EQ(batches, 4);
    std::string expected;
    for (uint64_t i = 0; i < 250; ++i) expected += block_bytes("gamma", i);
    EXPECT_TRUE(payload == expected);
  }

  // ListScenes asks every replica; a scene's admin token sees only that scene.
  std::vector<std::string> all;
  status = list_scenes(gateway.address(), token("*", Role::kAdmin), &all);
  ASSERT_TRUE(status.ok()) << status.error_message();
  std::vector<std::string> sorted = scenes;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(all, sorted);
  std::vector<std::string> one;
  ASSERT_TRUE(list_scenes(gateway.address(), token("delta", Role::kAdmin), &one).ok());
  EXPECT_EQ(one, std::vector<std::string>{"delta"});
  std::vector<std::string> none;
  EXPECT_EQ(list_scenes(gateway.address(), token("*", Role::kExplore), &none).error_code(),
            StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(list_scenes(gateway.address(), "garbage", &none).error_code(), StatusCode::UNAUTHENTICATED);
  for (const auto& b : backends) EXPECT_EQ(b->stats.list_calls.load(), 2) << "every replica is asked";

  // A backend that is down makes ListScenes fail rather than answer with a part.
  backends[1]->stop();
  EXPECT_EQ(list_scenes(gateway.address(), token("*", Role::kAdmin), &none).error_code(), StatusCode::UNAVAILABLE);
}

TEST(GatewayAdmin, OtherMethodsAreUnimplemented) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()));
  grpc::GenericStub stub(channel_to(gateway.address()));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 10s);
  rpc::add_bearer_token(context, token("*", Role::kAdmin));
  grpc::Slice slice(std::string("x"));
  grpc::ByteBuffer request(&slice, 1), response;
  // A unary call of a method the gateway does not relay.
  struct Call final : grpc::ClientUnaryReactor {
    void OnDone(const grpc::Status& status) override {
      SLAMCAST_HAPPENS_AFTER(this);  // gRPC runs OnDone after StartCall (rpc/happens_before.h)
      std::lock_guard lock(mutex);
      result = status;
      cv.notify_all();
    }
    std::mutex mutex;
    std::condition_variable cv;
    std::optional<grpc::Status> result;
  } call;
  SLAMCAST_HAPPENS_BEFORE(&call);
  {
    const rpc::GrpcCode grpc;
    stub.PrepareUnaryCall(&context, "/slamcast.v1.Ingest/Stream", grpc::StubOptions(), &request, &response, &call);
    call.StartCall();
  }
  std::unique_lock lock(call.mutex);
  call.cv.wait(lock, [&] { return call.result.has_value(); });
  EXPECT_EQ(call.result->error_code(), StatusCode::UNIMPLEMENTED) << "Ingest is internal";
  EXPECT_EQ(backend.stats.explore_streams.load(), 0);
}

// ---------------------------------------------------------------------------------------------
// Drain, health, reflection

TEST(GatewayServer, DrainEndsViewerStreamsAtOnce) {
  TestBackend backend;
  rpc::ServerOptions server;
  server.drain_timeout = 5s;
  auto gateway = std::make_unique<GatewayUnderTest>(GatewayUnderTest::options(backend.address(), backend.address()),
                                                    server);
  auto channel = channel_to(gateway->address());
  Viewer viewer(channel, token("lab", Role::kExplore));
  ASSERT_TRUE(viewer.join("lab").has_value());
  Camera camera(channel, token("lab", Role::kCapture));
  camera.hello("lab");
  ASSERT_TRUE(camera.read().has_value());

  const auto start = std::chrono::steady_clock::now();
  std::thread drain([&] { gateway->server().shutdown(); });
  // The viewer is told to go elsewhere right away...
  EXPECT_FALSE(viewer.read().has_value());
  EXPECT_EQ(viewer.finish().error_code(), StatusCode::UNAVAILABLE);
  EXPECT_LT(std::chrono::steady_clock::now() - start, 3s);
  // ...while a capture may still finish during the drain.
  v1::CaptureRequest end;
  end.mutable_end();
  ASSERT_TRUE(camera.write(end));
  const auto complete = camera.read();
  ASSERT_TRUE(complete.has_value());
  EXPECT_TRUE(complete->has_complete());
  EXPECT_TRUE(camera.finish().ok());
  drain.join();
  EXPECT_TRUE(eventually([&] { return backend.stats.done.load() == 2; }));
  // Every call to a backend ended with its stream, so the gateway's connections can close on
  // this thread (not as the last reference held by a call on a gRPC thread).
  EXPECT_TRUE(eventually([&] { return gateway->gateway().backend_calls() == 0; }));
  const auto destroyed = std::chrono::steady_clock::now();
  gateway.reset();
  EXPECT_LT(std::chrono::steady_clock::now() - destroyed, 5s);
}

grpc::health::v1::HealthCheckResponse::ServingStatus health(const std::string& address, const std::string& service) {
  auto stub = grpc::health::v1::Health::NewStub(channel_to(address));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 5s);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(service);
  grpc::health::v1::HealthCheckResponse response;
  if (!stub->Check(&context, request, &response).ok()) return grpc::health::v1::HealthCheckResponse::UNKNOWN;
  return response.status();
}

TEST(GatewayServer, HealthFollowsTheBackends) {
  TestBackend backend;
  auto options = GatewayUnderTest::options(backend.address(), "");
  GatewayUnderTest gateway(options);
  using grpc::health::v1::HealthCheckResponse;
  EXPECT_EQ(health(gateway.address(), ""), HealthCheckResponse::SERVING);
  EXPECT_EQ(health(gateway.address(), "slamcast.v1.Explore"), HealthCheckResponse::SERVING);
  EXPECT_EQ(health(gateway.address(), "slamcast.v1.Admin"), HealthCheckResponse::SERVING);
  EXPECT_EQ(health(gateway.address(), "slamcast.v1.Capture"), HealthCheckResponse::NOT_SERVING);
  Camera camera(channel_to(gateway.address()), token("lab", Role::kCapture));
  camera.hello("lab");
  EXPECT_EQ(camera.finish().error_code(), StatusCode::UNAVAILABLE);

  auto unresolved = GatewayUnderTest::options("dns:///no-such-replica.invalid:50052");
  GatewayUnderTest waiting(unresolved);
  EXPECT_EQ(health(waiting.address(), "slamcast.v1.Explore"), HealthCheckResponse::NOT_SERVING);
}

// Collects the raw answers of a generic call.
class RawCall : public rpc::ClientBidiStream<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  std::vector<std::string> answers;

 protected:
  void on_message(grpc::ByteBuffer& buffer) override {
    std::vector<grpc::Slice> slices;
    std::string bytes;
    if (buffer.Dump(&slices).ok()) {
      for (const auto& slice : slices) bytes.append(reinterpret_cast<const char*>(slice.begin()), slice.size());
    }
    answers.push_back(std::move(bytes));
  }
};

// The reflection service lists the relayed services under their real names.
TEST(GatewayServer, ReflectionListsTheServices) {
  TestBackend backend;
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()));
  const auto* pool = google::protobuf::DescriptorPool::generated_pool();
  const auto* request_type = pool->FindMessageTypeByName("grpc.reflection.v1alpha.ServerReflectionRequest");
  const auto* response_type = pool->FindMessageTypeByName("grpc.reflection.v1alpha.ServerReflectionResponse");
  ASSERT_NE(request_type, nullptr);
  ASSERT_NE(response_type, nullptr);
  auto* factory = google::protobuf::MessageFactory::generated_factory();
  std::unique_ptr<google::protobuf::Message> request(factory->GetPrototype(request_type)->New());
  request->GetReflection()->SetString(request.get(), request_type->FindFieldByName("list_services"), "");
  grpc::Slice slice(request->SerializeAsString());
  grpc::GenericStub stub(channel_to(gateway.address()));
  auto call = std::make_shared<RawCall>();
  call->send(grpc::ByteBuffer(&slice, 1));
  call->writes_done();
  call->start([&](grpc::ClientContext* context, grpc::ClientBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* r) {
    stub.PrepareBidiStreamingCall(context, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
                                  grpc::StubOptions(), r);
  });
  ASSERT_TRUE(call->wait().ok());
  ASSERT_EQ(call->answers.size(), 1u);
  std::unique_ptr<google::protobuf::Message> response(factory->GetPrototype(response_type)->New());
  ASSERT_TRUE(response->ParseFromString(call->answers[0]));
  const std::string text = response->DebugString();
  EXPECT_NE(text.find("slamcast.v1.Explore"), std::string::npos) << text;
  EXPECT_NE(text.find("slamcast.v1.Capture"), std::string::npos) << text;
  EXPECT_NE(text.find("grpc.health.v1.Health"), std::string::npos) << text;
}

TEST(GatewayServer, TlsForClients) {
  const Certificate cert = make_self_signed_certificate();
  TempDir dir;
  TestBackend backend;
  rpc::ServerOptions server;
  server.tls_cert_file = dir.write("cert.pem", cert.cert_pem);
  server.tls_key_file = dir.write("key.pem", cert.key_pem);
  GatewayUnderTest gateway(GatewayUnderTest::options(backend.address()), server);
  rpc::ChannelOptions tls;
  tls.target = gateway.address();
  tls.tls = true;
  tls.tls_ca_file = dir.write("ca.pem", cert.cert_pem);
  tls.tls_server_name = "localhost";
  {
    Viewer viewer(rpc::make_channel(tls), token("lab", Role::kExplore));
    ASSERT_TRUE(viewer.join("lab").has_value());
    EXPECT_TRUE(viewer.finish().ok());
  }
  Viewer plaintext(channel_to(gateway.address()), token("lab", Role::kExplore));
  EXPECT_FALSE(plaintext.join("lab").has_value());
  EXPECT_EQ(plaintext.finish().error_code(), StatusCode::UNAVAILABLE);
}

TEST(GatewayServer, OptionsAreChecked) {
  rpc::Metrics metrics;
  auto options = GatewayUnderTest::options("127.0.0.1:1");
  options.token_secret.reset();
  EXPECT_THROW(gateway::Gateway(options, metrics), Error);
  options = GatewayUnderTest::options("not an address");
  EXPECT_THROW(gateway::Gateway(options, metrics), Error);
  options = GatewayUnderTest::options("");
  EXPECT_THROW(gateway::Gateway(options, metrics), Error);
  options = GatewayUnderTest::options("127.0.0.1:1");
  options.max_requests_per_second = -1;
  EXPECT_THROW(gateway::Gateway(options, metrics), Error);
}

}  // namespace
}  // namespace slamcast::test
