// The exploration SDK against a real model server (and gateway) on loopback: the local model must
// end equal to the server's bit for bit, through cut connections, pauses and fresh sessions;
// bad tokens, unknown scenes and bad options give clear errors.

#include <gtest/gtest.h>

#include <cstdlib>
#include <random>

#include <filesystem>
#include <fstream>

#include "fixture.h"
#include "slamcast/testing/expect_error.h"
#include "tcp_proxy.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

uint32_t test_seed() {
  if (const char* s = std::getenv("SLAMCAST_TEST_SEED")) return static_cast<uint32_t>(std::strtoul(s, nullptr, 10));
  return std::random_device{}();
}

TEST_F(ClientTest, ResumesAfterCutConnectionsAndEndsBitExact) {
  const uint32_t seed = test_seed();
  SCOPED_TRACE("SLAMCAST_TEST_SEED=" + std::to_string(seed));
  std::mt19937 random(seed);

  auto batches = record_batches(make_model(1), 40);
  const auto refinement = record_batches(make_model(2, true), 40);
  batches.insert(batches.end(), refinement.begin(), refinement.end());

  auto source = std::make_shared<IngestClient>();
  source->open(channel_, "room");
  ASSERT_TRUE(source->welcome());
  source->send_blocks(1, batches[0], codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(source->wait_ack(1));

  TcpProxy proxy(server_->port());
  client::ExploreClient explorer(small_steps("127.0.0.1:" + std::to_string(proxy.port()), "room"));
  explorer.start();
  const std::string session = explorer.status().session_id;
  ASSERT_FALSE(session.empty());

  // Three cuts at random points of the ingest, one of them while the proxy refuses connections
  // for a while (the client backs off and retries).
  std::vector<size_t> cuts;
  for (int i = 0; i < 3; ++i) cuts.push_back(std::uniform_int_distribution<size_t>(1, batches.size() - 1)(random));
  uint64_t sequence = 1;
  for (size_t i = 1; i < batches.size(); ++i) {
    source->send_blocks(++sequence, batches[i], codec::CodecId::kTsdfShuffleZstd);
    ASSERT_TRUE(source->wait_ack(sequence));
    std::this_thread::sleep_for(std::chrono::milliseconds(std::uniform_int_distribution<int>(0, 30)(random)));
    for (size_t c = 0; c < cuts.size(); ++c) {
      if (cuts[c] != i) continue;
      if (c == 0) proxy.set_refusing(true);
      proxy.cut();
      if (c == 0) {
        std::this_thread::sleep_for(std::chrono::milliseconds(300));
        proxy.set_refusing(false);
      }
    }
  }
  end_capture(*source, sequence + 1);
  ASSERT_TRUE(explorer.wait_complete(std::chrono::seconds(30))) << explorer.status().last_error;

  const client::ClientStatus status = explorer.status();
  EXPECT_GE(status.connects, 2u);  // cuts at the same batch count once
  EXPECT_EQ(status.fresh_starts, 0u);
  EXPECT_TRUE(status.resumed);
  EXPECT_EQ(status.session_id, session);
  EXPECT_EQ(status.backlog_blocks, 0u);
  const McMap server_model = export_mc(channel_, "room");
  ASSERT_GT(server_model.size(), 300u);
  EXPECT_EQ(difference(server_model, explorer.model().blocks()), "");
  EXPECT_EQ(explorer.model().unmeshed(), 0u);
  EXPECT_GT(explorer.model().mesh().triangle_count(), server_model.size());
}

TEST_F(ClientTest, PauseKeepsTheSessionAndCatchesUpWithChanges) {
  auto source = ingest(channel_, "lab", record_batches(make_model(3), 100));
  client::ExploreClient explorer(small_steps(direct(), "lab"));
  explorer.start();
  ASSERT_TRUE(explorer.wait_until([](const client::ClientStatus& s) { return s.pending_blocks == 0 && s.backlog_blocks == 0; },
                                  std::chrono::seconds(20)));
  explorer.pause();
  ASSERT_TRUE(explorer.wait_until([](const client::ClientStatus& s) { return !s.connected; }, std::chrono::seconds(5)));
  // The model changes while the viewer is away.
  const auto second = record_batches(make_model(4, true), 100);
  uint64_t sequence = record_batches(make_model(3), 100).size();
  for (const auto& batch : second) source->send_blocks(++sequence, batch, codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(source->wait_ack(sequence));
  end_capture(*source, sequence + 1);
  explorer.resume();
  ASSERT_TRUE(explorer.wait_until([](const client::ClientStatus& s) { return s.connects >= 2; }, std::chrono::seconds(10)));
  ASSERT_TRUE(explorer.wait_complete(std::chrono::seconds(20)));
  EXPECT_TRUE(explorer.status().resumed);
  EXPECT_EQ(difference(export_mc(channel_, "lab"), explorer.model().blocks()), "");
}

// A link whose handshakes take longer than gRPC's reconnection backoff (a far or congested
// network; a loaded server) still connects: each attempt is given the whole connect timeout.
TEST_F(ClientTest, ConnectsOverALinkWithSlowHandshakes) {
  const auto model = make_model(6);
  const auto batches = record_batches(model, 200);
  auto source = ingest(channel_, "far", batches);
  end_capture(*source, batches.size() + 1);

  TcpProxy slow(server_->port());
  slow.set_handshake_delay(std::chrono::milliseconds(1500));
  client::ExploreClient explorer(small_steps("127.0.0.1:" + std::to_string(slow.port()), "far"));
  explorer.start();
  ASSERT_TRUE(explorer.wait_complete(std::chrono::seconds(20))) << explorer.status().last_error;
  EXPECT_EQ(difference(convert_model(model), explorer.model().blocks()), "");
  EXPECT_EQ(slow.connections_accepted(), 1u) << "the first attempt must not have timed out";
}

TEST_F(ClientTest, UnknownSessionStartsFreshAndUnknownSceneIsAClearError) {
  const auto model = make_model(5);
  const auto batches = record_batches(model, 200);
  auto source = ingest(channel_, "hall", batches);
  end_capture(*source, batches.size() + 1);

  auto options = small_steps(direct(), "hall");
  options.session_id = "no-such-session";
  options.acknowledged_batch = 17;
  client::ExploreClient fresh(options);
  fresh.start();
  EXPECT_FALSE(fresh.status().resumed);
  EXPECT_NE(fresh.status().session_id, "no-such-session");
  EXPECT_EQ(fresh.status().fresh_starts, 1u);
  ASSERT_TRUE(fresh.wait_complete(std::chrono::seconds(20)));
  EXPECT_EQ(difference(convert_model(model), fresh.model().blocks()), "");

  client::ExploreClient nowhere(small_steps(direct(), "nowhere"));
  try {
    nowhere.start();
    FAIL() << "a scene the server does not hold must fail";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kNotFound);
    EXPECT_NE(std::string(e.what()).find("nowhere"), std::string::npos) << e.what();
  }
}

TEST_F(ClientTest, SavedStateResumesInAnotherProcess) {
  const auto model = make_model(10, true);
  const auto batches = record_batches(model, 50);
  auto source = ingest(channel_, "office", batches);
  TempDir dir;
  const std::string state = dir.path() + "/viewer.state";
  std::string session;
  {
    auto options = small_steps(direct(), "office");
    options.rate.max_blocks = 16;
    options.rate.max_rate_hz = 20;
    client::ExploreClient first(options);
    first.start();
    session = first.status().session_id;
    ASSERT_TRUE(first.wait_until([](const client::ClientStatus& s) { return s.local_blocks > 100; }, std::chrono::seconds(20)));
    first.save_state(state);  // while batches still arrive
  }
  end_capture(*source, batches.size() + 1);

  auto options = small_steps(direct(), "office");
  options.state_file = state;
  client::ExploreClient second(options);
  second.start();
  EXPECT_TRUE(second.status().resumed);
  EXPECT_EQ(second.status().session_id, session);
  EXPECT_EQ(second.status().fresh_starts, 0u);
  EXPECT_GT(second.model().block_count(), 100u);  // the saved model, before any batch
  ASSERT_TRUE(second.wait_complete(std::chrono::seconds(20)));
  const McMap server_model = export_mc(channel_, "office");
  EXPECT_EQ(difference(server_model, second.model().blocks()), "");
  EXPECT_LT(second.status().blocks_received, server_model.size());  // only what was missing

  // A state file of another session, and a damaged one, are refused before connecting.
  auto other = small_steps(direct(), "office");
  other.state_file = state;
  other.session_id = "someone-else";
  EXPECT_THROW(client::ExploreClient(other).start(), Error);
  const std::string damaged = dir.write("damaged.state", "SCVS\x01\x00\x00\x00garbage");
  auto broken = small_steps(direct(), "office");
  broken.state_file = damaged;
  try {
    client::ExploreClient(broken).start();
    FAIL() << "a damaged state file must be refused";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(std::string(e.what()).find("damaged.state"), std::string::npos) << e.what();
  }
}

TEST_F(ClientTest, WaitsForASceneThatACaptureCreatesLater) {
  auto options = small_steps(direct(), "later");
  options.wait_for_scene = true;
  options.start_timeout = std::chrono::seconds(20);
  client::ExploreClient explorer(options);
  auto started = std::async(std::launch::async, [&] { explorer.start(); });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto model = make_model(6);
  const auto batches = record_batches(model, 100);
  auto source = ingest(channel_, "later", batches);
  end_capture(*source, batches.size() + 1);
  ASSERT_EQ(started.wait_for(std::chrono::seconds(20)), std::future_status::ready);
  started.get();
  ASSERT_TRUE(explorer.wait_complete(std::chrono::seconds(20)));
  EXPECT_EQ(difference(convert_model(model), explorer.model().blocks()), "");
}

TEST_F(ClientTest, BadOptionsAndUnreachableServersAreClearErrors) {
  test_support::expect_error([&] { client::ExploreClient c(small_steps("", "lab")); }, ErrorCode::kInvalidArgument);
  test_support::expect_error([&] { client::ExploreClient c(small_steps(direct(), "bad scene!")); }, ErrorCode::kInvalidArgument);
  test_support::expect_error(
      [&] {
        auto o = small_steps(direct(), "lab");
        o.codec = codec::CodecId::kTsdfZstd;
        client::ExploreClient c(o);
      },
      ErrorCode::kInvalidArgument);
  test_support::expect_error(
      [&] {
        auto o = small_steps(direct(), "lab");
        o.rate.min_rate_hz = 0;
        client::ExploreClient c(o);
      },
      ErrorCode::kInvalidArgument);
  // Nothing listens there: kUnavailable once start_timeout has passed.
  TcpProxy refusing(1);
  refusing.set_refusing(true);
  auto o = small_steps("127.0.0.1:" + std::to_string(refusing.port()), "lab");
  o.start_timeout = std::chrono::seconds(1);
  const auto t0 = std::chrono::steady_clock::now();
  test_support::expect_error([&] { client::ExploreClient(o).start(); }, ErrorCode::kUnavailable);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(10));
}

TEST_F(ClientTest, PeersTexturesAndResets) {
  const auto model = make_model(7);
  const auto batches = record_batches(model, 100);
  auto source = ingest(channel_, "studio", batches);
  uint64_t sequence = batches.size();

  auto a_options = small_steps(direct(), "studio");
  a_options.client_name = "viewer A";
  auto b_options = a_options;
  b_options.client_name = "viewer B";
  client::ExploreClient a(a_options), b(b_options);
  a.start();
  b.start();

  // A viewer that has sent no pose yet is listed without one.
  ASSERT_TRUE(eventually(
      [&] {
        for (const auto& p : b.peers()) {
          if (p.name == "viewer A") return true;
        }
        return false;
      },
      std::chrono::seconds(10)));
  for (const auto& p : b.peers()) {
    if (p.name == "viewer A") {
      EXPECT_FALSE(p.pose.has_value());
    }
  }

  // A's pose reaches B; the capture camera reaches both and is remembered after the capture.
  Pose pose;
  pose.translation = {0.1f, 0.2f, -0.5f};
  const Intrinsics k{640, 480, 500, 500, 319.5f, 239.5f};
  a.set_pose(pose, k);
  v1::IngestRequest camera;
  camera.mutable_camera()->mutable_pose()->mutable_translation()->set_z(-1.0f);
  for (int i = 0; i < 9; ++i) camera.mutable_camera()->mutable_pose()->add_rotation(i % 4 == 0 ? 1.0f : 0.0f);
  auto* ci = camera.mutable_camera()->mutable_intrinsics();
  ci->set_width(640);
  ci->set_height(480);
  ci->set_fx(525);
  ci->set_fy(525);
  ci->set_cx(319.5f);
  ci->set_cy(239.5f);
  camera.mutable_camera()->set_tracking(v1::TRACKING_STATE_TRACKING);
  source->send(camera);
  ASSERT_TRUE(eventually(
      [&] {
        bool a_seen = false;
        for (const auto& p : b.peers()) {
          a_seen = a_seen || (p.kind == client::Peer::Kind::kViewer && p.name == "viewer A" && p.pose.has_value());
        }
        return a_seen && b.last_capture_camera().has_value();
      },
      std::chrono::seconds(10)));
  for (const auto& p : b.peers()) {
    if (p.name != "viewer A") continue;
    ASSERT_TRUE(p.pose.has_value());
    EXPECT_EQ(p.pose->translation, pose.translation);
    ASSERT_TRUE(p.intrinsics.has_value());
    EXPECT_EQ(*p.intrinsics, k);
  }
  EXPECT_EQ(b.last_capture_camera()->pose->translation.z, -1.0f);
  EXPECT_EQ(b.last_capture_camera()->intrinsics->fx, 525.0f);

  // Texture: the capture side answers with a raw RGB image; one that comes without a pose is no
  // use for projective texturing and fails the request.
  const auto answer_texture = [&](bool with_pose) {
    auto texture = a.request_texture();
    const auto texture_request = source->next_texture_request();
    EXPECT_TRUE(texture_request.has_value());
    if (!texture_request) return texture;
    v1::IngestRequest answer;
    auto* image = answer.mutable_texture();
    image->set_request_id(texture_request->request_id());
    image->mutable_image()->set_codec(v1::COLOR_CODEC_RAW_RGB8);
    image->mutable_image()->set_width(4);
    image->mutable_image()->set_height(2);
    std::string raw = std::string("SCCR") + std::string("\x04\x00\x02\x00", 4);
    for (int i = 0; i < 4 * 2 * 3; ++i) raw.push_back(static_cast<char>(i * 10));
    image->mutable_image()->set_data(raw);
    *image->mutable_intrinsics() = camera.camera().intrinsics();
    if (with_pose) *image->mutable_pose() = camera.camera().pose();
    image->set_timestamp(12.5);
    source->send(answer);
    return texture;
  };
  auto poseless = answer_texture(false);
  ASSERT_EQ(poseless.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  try {
    poseless.get();
    FAIL() << "a texture without a pose";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(std::string(e.what()).find("pose"), std::string::npos) << e.what();
  }
  auto texture = answer_texture(true);
  ASSERT_EQ(texture.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  const client::Texture t = texture.get();
  EXPECT_EQ(t.width, 4);
  EXPECT_EQ(t.height, 2);
  ASSERT_EQ(t.rgb.size(), 24u);
  EXPECT_EQ(t.rgb[5], 50);
  EXPECT_EQ(t.timestamp, 12.5);
  EXPECT_EQ(t.pose.translation.z, -1.0f);

  // Reset: the capture side deletes the blocks in the box; their removals reach the viewer.
  ASSERT_TRUE(a.wait_until([](const client::ClientStatus& s) { return s.pending_blocks == 0 && s.backlog_blocks == 0; },
                           std::chrono::seconds(20)));
  const client::Box region{{0.0f, 0.0f, 0.0f}, {0.4f, 0.4f, 0.8f}};
  auto reset = a.reset_region(region);
  const auto reset_request = source->next_reset();
  ASSERT_TRUE(reset_request.has_value());
  std::vector<uint64_t> inside;
  for (const auto& [key, block] : model) {
    const BlockCoord c = BlockKey(key).coord();
    if (c.x * 8 * kVoxel < 0.4f && c.y * 8 * kVoxel < 0.4f) inside.push_back(key);
  }
  ASSERT_FALSE(inside.empty());
  source->send_removal(++sequence, reset_request->reset_id(), inside);
  ASSERT_EQ(reset.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_EQ(reset.get(), inside.size());
  end_capture(*source, sequence + 1);
  ASSERT_TRUE(a.wait_complete(std::chrono::seconds(20)));
  const McMap server_model = export_mc(channel_, "studio");
  EXPECT_EQ(difference(server_model, a.model().blocks()), "");
  EXPECT_FALSE(a.model().block(BlockKey(inside.front())).has_value());
  EXPECT_TRUE(b.last_capture_camera().has_value());  // remembered after the capture ended

  // Without a capture, textures and resets fail with kFailedPrecondition.
  auto late = a.request_texture();
  ASSERT_EQ(late.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  try {
    late.get();
    FAIL() << "no capture runs";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition) << e.what();
  }
  EXPECT_THROW(a.reset_region({{1, 1, 1}, {0, 0, 0}}), Error);
}

TEST_F(GatewayClientTest, StreamsThroughTheGatewayAndRejectsBadTokens) {
  const auto model = make_model(8);
  const auto batches = record_batches(model, 100);
  auto source = ingest(channel_, "lab", batches);
  end_capture(*source, batches.size() + 1);

  client::ExploreClient good(through_gateway("lab", token("lab", rpc::Role::kExplore)));
  good.start();
  ASSERT_TRUE(good.wait_complete(std::chrono::seconds(20)));
  EXPECT_EQ(difference(convert_model(model), good.model().blocks()), "");

  auto expect_code = [&](const std::string& bearer, ErrorCode code, const std::string& scene = "lab") {
    client::ExploreClient c(through_gateway(scene, bearer));
    try {
      c.start();
      ADD_FAILURE() << "token accepted: " << bearer;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), code) << e.what();
    }
  };
  expect_code("", ErrorCode::kUnauthenticated);
  expect_code("sc1.not-a-token", ErrorCode::kUnauthenticated);
  const rpc::TokenSecret other(rpc::TokenSecret::generate());
  expect_code(rpc::mint_token(other, rpc::make_claims("lab", rpc::Role::kExplore, std::chrono::hours(1))),
              ErrorCode::kUnauthenticated);
  expect_code(token("lab", rpc::Role::kExplore, std::chrono::seconds(60), rpc::Clock::now() - std::chrono::hours(1)),
              ErrorCode::kUnauthenticated);
  expect_code(token("other", rpc::Role::kExplore), ErrorCode::kPermissionDenied);
  expect_code(token("lab", rpc::Role::kCapture), ErrorCode::kPermissionDenied);
}

}  // namespace
}  // namespace slamcast::test
