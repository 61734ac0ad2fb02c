// The reconstruction service on loopback with a real model server: 7-Scenes frames in, the
// model server's blocks out, equal to the reconstruction's; bad frames, drops, limits, resets,
// textures and metrics.

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <condition_variable>
#include <mutex>
#include <thread>

#include "fixture.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/proto_convert.h"
#include "slamcast/rpc/server.h"
#include "slamcast/v1/capture.grpc.pb.h"
#include "slamcast/v1/ingest.grpc.pb.h"

namespace slamcast::test {
namespace {

class ReconstructionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(std::filesystem::exists(seven_scenes())) << "no " << seven_scenes() << " (the 7-Scenes test data; set SLAMCAST_DATA_DIR, CI has it)";
    model_server_ = std::make_unique<model_server::ModelServer>(test_config());
    model_server_->start();
  }

  void start_reconstruction(reconstruction::ReconstructionConfig config) {
    reconstruction_ = std::make_unique<reconstruction::ReconstructionServer>(std::move(config));
    reconstruction_->start();
    channel_ = channel_to(reconstruction_->port());
  }
  void start_reconstruction() { start_reconstruction(reconstruction_config(model_server_->port(), reports_)); }

  // The session's final model equals the model server's scene, block for block and bit for bit.
  void expect_same_model(const reconstruction::SessionReport& report) {
    ASSERT_TRUE(report.complete) << report.error;
    const TsdfMap ours = to_map(report.blocks);
    const TsdfMap theirs = model_server_blocks(*model_server_, report.scene_id);
    EXPECT_GT(ours.size(), 100u);
    EXPECT_EQ(ours.size(), theirs.size());
    EXPECT_EQ(difference(ours, theirs), "");
  }

  Reports reports_;
  std::unique_ptr<model_server::ModelServer> model_server_;
  std::unique_ptr<reconstruction::ReconstructionServer> reconstruction_;
  std::shared_ptr<grpc::Channel> channel_;
};

TEST_F(ReconstructionTest, HundredFramesEndEqualAtTheModelServer) {
  start_reconstruction();
  const size_t frames = scaled_frames(100);
  const auto feed = seven_scenes_feed(frames);
  const capture::PlayResult result = capture::play(*feed, channel_, fast_play("office"));
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  EXPECT_EQ(result.accepted.backend(), "cpu");
  EXPECT_FLOAT_EQ(result.accepted.voxel_size(), 0.01f);
  EXPECT_EQ(result.progress.sent, frames);
  EXPECT_EQ(result.complete->frames_received(), frames);
  EXPECT_EQ(result.complete->frames_fused(), frames) << "rate 0 with the window must drop nothing";
  EXPECT_EQ(result.complete->frames_dropped(), 0u);
  EXPECT_EQ(result.progress.tracking, v1::TRACKING_STATE_PROVIDED);

  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  expect_same_model(*report);
  EXPECT_EQ(report->model_blocks, report->blocks.size());
  EXPECT_GE(report->blocks_sent, report->blocks.size());
  EXPECT_EQ(result.complete->blocks_sent(), report->blocks_sent);
  EXPECT_GT(report->packages_sent, 0u);
  EXPECT_EQ(report->ack_latencies.size(), report->packages_sent);
  // Lossless shuffle + zstd: well under 40 % of the raw 6 KiB per block.
  EXPECT_LT(static_cast<double>(report->payload_bytes_sent) / static_cast<double>(report->blocks_sent), 0.4 * 6144);
}

TEST_F(ReconstructionTest, CorruptFrameIsRejectedAndTheSessionGoesOn) {
  start_reconstruction();
  const auto feed = seven_scenes_feed(12, 4);
  std::vector<v1::RgbdFrame> frames;
  for (size_t i = 0; i < feed->size(); ++i) frames.push_back(feed->frame(i, true));
  // Frame 5: a PNG cut in half; frame 8: a depth image of the wrong size.
  frames[4].mutable_depth()->mutable_data()->resize(frames[4].depth().data().size() / 2);
  frames[7].mutable_depth()->set_width(320);
  const capture::PlayResult result = capture::play_frames(feed->hello(), frames, channel_, fast_play("corrupt"));
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  ASSERT_EQ(result.rejections.size(), 2u);
  EXPECT_EQ(result.rejections[0].sequence(), 5u);
  EXPECT_EQ(result.rejections[0].error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_NE(result.rejections[0].error().message().find("frame.depth"), std::string::npos)
      << result.rejections[0].error().message();
  EXPECT_EQ(result.rejections[1].sequence(), 8u);
  EXPECT_EQ(result.rejections[1].error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_EQ(result.complete->frames_fused(), 10u);
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  EXPECT_EQ(report->frames_rejected, 2u);
  expect_same_model(*report);
}

TEST_F(ReconstructionTest, BadFramesOfOtherKinds) {
  start_reconstruction();
  const auto feed = seven_scenes_feed(3, 10);
  std::vector<v1::RgbdFrame> frames;
  for (size_t i = 0; i < feed->size(); ++i) frames.push_back(feed->frame(i, true));
  v1::RgbdFrame repeat = frames[1];  // sequence does not increase
  v1::RgbdFrame no_pose = frames[2];
  no_pose.set_sequence(10);
  no_pose.clear_pose();
  v1::RgbdFrame bad_codec = frames[2];
  bad_codec.set_sequence(11);
  bad_codec.mutable_color()->set_codec(static_cast<v1::ColorCodec>(77));
  v1::RgbdFrame bad_rotation = frames[2];
  bad_rotation.set_sequence(12);
  bad_rotation.mutable_pose()->set_rotation(0, 3.0f);
  frames.insert(frames.begin() + 2, repeat);
  frames.push_back(no_pose);
  frames.push_back(bad_codec);
  frames.push_back(bad_rotation);
  const capture::PlayResult result = capture::play_frames(feed->hello(), frames, channel_, fast_play("bad-frames"));
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_EQ(result.rejections.size(), 4u);
  for (const auto& ack : result.rejections) {
    EXPECT_EQ(ack.error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT)) << ack.error().message();
  }
  // Acknowledgements come in frame order, whichever thread (receiver, decoder) rejected the frame.
  const uint64_t expected_sequences[] = {2, 10, 11, 12};
  for (size_t i = 0; i < 4; ++i) EXPECT_EQ(result.rejections[i].sequence(), expected_sequences[i]);
  EXPECT_NE(result.rejections[0].error().message().find("does not increase"), std::string::npos)
      << result.rejections[0].error().message();
  EXPECT_NE(result.rejections[1].error().message().find("pose"), std::string::npos)
      << result.rejections[1].error().message();
  EXPECT_NE(result.rejections[2].error().message().find("colour codec"), std::string::npos)
      << result.rejections[2].error().message();
  EXPECT_NE(result.rejections[3].error().message().find("orthonormal"), std::string::npos)
      << result.rejections[3].error().message();
  EXPECT_EQ(result.complete->frames_fused(), 3u);
}

// A client that sends far faster than fusion loses frames, never time: every frame gets its
// ack, in order, and the queue never holds more than its limit.
TEST_F(ReconstructionTest, FramesFasterThanFusionAreDroppedAndCounted) {
  start_reconstruction();
  const auto feed = seven_scenes_feed(40);
  auto options = fast_play("flood");
  options.window = 1000;  // no flow control at all
  const capture::PlayResult result = capture::play(*feed, channel_, options);
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  EXPECT_EQ(result.progress.acknowledged, 40u);
  EXPECT_GT(result.complete->frames_dropped(), 0u);
  EXPECT_EQ(result.complete->frames_fused() + result.complete->frames_dropped(), 40u);
  EXPECT_GE(result.complete->frames_fused(), 2u);
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  expect_same_model(*report);
  const std::string text = http_get("127.0.0.1", reconstruction_->metrics_port(), "/metrics").body;
  EXPECT_EQ(prometheus_value(text, "slamcast_reconstruction_frames_total", "state=\"dropped\""),
            static_cast<double>(result.complete->frames_dropped()));
}

TEST_F(ReconstructionTest, HelloProblemsEndTheCall) {
  start_reconstruction();
  const auto feed = seven_scenes_feed(1);
  auto expect_code = [&](v1::CaptureHello hello, capture::PlayOptions options, grpc::StatusCode code) {
    const capture::PlayResult result = capture::play_frames(hello, {}, channel_, options);
    EXPECT_EQ(result.status.error_code(), code) << result.status.error_message();
  };
  expect_code(feed->hello(), fast_play("bad scene!"), grpc::StatusCode::INVALID_ARGUMENT);
  expect_code(feed->hello(), fast_play("tiny", 0.0005f), grpc::StatusCode::INVALID_ARGUMENT);
  v1::CaptureHello no_scale = feed->hello();
  no_scale.set_depth_scale(0);
  expect_code(no_scale, fast_play("no-scale"), grpc::StatusCode::INVALID_ARGUMENT);
  v1::CaptureHello no_camera = feed->hello();
  no_camera.clear_depth_intrinsics();
  expect_code(no_camera, fast_play("no-camera"), grpc::StatusCode::INVALID_ARGUMENT);
  // The model server holds "office-5mm" at 5 mm; a 1 cm capture of it is refused.
  {
    const capture::PlayResult first = capture::play_frames(feed->hello(), {feed->frame(0, true)}, channel_,
                                                           fast_play("office-5mm", 0.005f));
    ASSERT_TRUE(first.status.ok()) << first.status.error_message();
  }
  expect_code(feed->hello(), fast_play("office-5mm", 0.01f), grpc::StatusCode::FAILED_PRECONDITION);
}

TEST_F(ReconstructionTest, SessionLimitsAndOneCapturePerScene) {
  auto config = reconstruction_config(model_server_->port(), reports_);
  config.max_sessions = 2;
  start_reconstruction(config);
  const auto feed = seven_scenes_feed(30);
  // Two slow captures hold both sessions.
  auto slow = fast_play("scene-a");
  slow.rate = 10;
  capture::PlayResult a, b;
  std::jthread ta([&] { a = capture::play(*feed, channel_, slow); });
  ASSERT_TRUE(eventually([&] { return reconstruction_->active_sessions() == 1; }));
  {
    const capture::PlayResult same = capture::play_frames(feed->hello(), {}, channel_, fast_play("scene-a"));
    EXPECT_EQ(same.status.error_code(), grpc::StatusCode::ALREADY_EXISTS) << same.status.error_message();
  }
  auto slow_b = slow;
  slow_b.scene_id = "scene-b";
  std::jthread tb([&] { b = capture::play(*feed, channel_, slow_b); });
  ASSERT_TRUE(eventually([&] { return reconstruction_->active_sessions() == 2; }));
  {
    const capture::PlayResult third = capture::play_frames(feed->hello(), {}, channel_, fast_play("scene-c"));
    EXPECT_EQ(third.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << third.status.error_message();
  }
  ta.join();
  tb.join();
  EXPECT_TRUE(a.status.ok()) << a.status.error_message();
  EXPECT_TRUE(b.status.ok()) << b.status.error_message();
  EXPECT_TRUE(eventually([&] { return reconstruction_->active_sessions() == 0; }));
  // Capacity is back.
  const capture::PlayResult again = capture::play_frames(feed->hello(), {feed->frame(0, true)}, channel_,
                                                         fast_play("scene-c"));
  EXPECT_TRUE(again.status.ok()) << again.status.error_message();
}

// A viewer's reset deletes the blocks in view at the reconstruction and at the model server;
// a viewer's texture request is answered with the latest colour frame.
TEST_F(ReconstructionTest, ResetsAndTexturesReachTheCapture) {
  start_reconstruction();
  const auto feed = seven_scenes_feed(60);
  auto options = fast_play("live");
  options.rate = 15;
  capture::PlayResult result;
  std::jthread player([&] { result = capture::play(*feed, channel_, options); });

  auto viewer = std::make_shared<Viewer>();
  ASSERT_TRUE(eventually([&] { return model_server_->scenes().find("live") != nullptr; }, 20s));
  viewer->open(channel_to(model_server_->port()), "live");
  ASSERT_TRUE(viewer->welcome());
  std::this_thread::sleep_for(500ms);  // some frames fused

  // A texture answer is best effort (the uplink drops it when its queue is full, as under a
  // slow sanitizer run): the viewer asks again until one comes.
  std::optional<v1::ExploreResponse> image;
  for (int attempt = 0; attempt < 10 && !image; ++attempt) {
    v1::ExploreRequest texture;
    texture.mutable_texture_request()->set_request_id(41);
    viewer->send(texture);
    image = viewer->wait_other([](const v1::ExploreResponse& m) { return m.has_texture(); }, 3s);
  }
  ASSERT_TRUE(image);
  EXPECT_EQ(image->texture().request_id(), 41u);
  EXPECT_EQ(image->texture().image().codec(), v1::COLOR_CODEC_JPEG);
  EXPECT_EQ(image->texture().image().width(), 640u);
  EXPECT_EQ(image->texture().pose().rotation_size(), 9);

  v1::ExploreRequest reset;
  reset.mutable_reset()->set_request_id(42);
  auto* box = reset.mutable_reset()->mutable_region()->mutable_box();
  box->mutable_min()->set_x(-10);
  box->mutable_min()->set_y(-10);
  box->mutable_min()->set_z(-10);
  box->mutable_max()->set_x(10);
  box->mutable_max()->set_y(10);
  box->mutable_max()->set_z(10);
  viewer->send(reset);
  const auto done = viewer->wait_other([](const v1::ExploreResponse& m) { return m.has_reset_done(); }, 20s);
  ASSERT_TRUE(done);
  EXPECT_EQ(done->reset_done().request_id(), 42u);

  player.join();
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  // The capture device hears of it: the blocks in view were deleted (the model server had
  // only those of them that had been streamed, which its ResetDone counts).
  ASSERT_EQ(result.resets.size(), 1u);
  EXPECT_GT(result.resets[0].removed_blocks(), 0u);
  EXPECT_GE(result.resets[0].removed_blocks(), done->reset_done().removed_blocks());
  EXPECT_EQ(result.resets[0].region().box().max().x(), 10.0f);
  viewer->cancel();
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  expect_same_model(*report);
}

v1::ExploreRequest box_reset(uint64_t id, Vec3f min, Vec3f max) {
  v1::ExploreRequest request;
  request.mutable_reset()->set_request_id(id);
  auto* box = request.mutable_reset()->mutable_region()->mutable_box();
  rpc::to_proto(min, *box->mutable_min());
  rpc::to_proto(max, *box->mutable_max());
  return request;
}

// A reset of a region deletes only the visible blocks inside it: a box beside the scene
// deletes none, half of the view some, the whole world the rest; afterwards the model server
// still ends with exactly the reconstruction's model.
TEST_F(ReconstructionTest, RegionResetsDeleteOnlyTheBlocksInside) {
  start_reconstruction();
  const size_t kHold = scaled_frames(30);
  HeldFeed feed(seven_scenes_feed(scaled_frames(40)), kHold);
  capture::PlayResult result;
  std::jthread player([&] { result = capture::play(feed, channel_, fast_play("regions")); });
  const auto fused = [&] {
    const std::string text = http_get("127.0.0.1", reconstruction_->metrics_port(), "/metrics").body;
    return prometheus_value(text, "slamcast_reconstruction_frames_total", "state=\"fused\"").value_or(0);
  };
  const bool paused = eventually([&] { return fused() == static_cast<double>(kHold); }, 40s);
  auto viewer = std::make_shared<Viewer>();
  std::vector<uint32_t> server_removed;
  if (paused && eventually([&] { return model_server_->scenes().find("regions") != nullptr; }, 20s)) {
    viewer->open(channel_to(model_server_->port()), "regions");
    if (viewer->welcome()) {
      // Split the view by the world axis most across the viewing direction, through the camera.
      const v1::Pose pose = feed.frame(kHold - 1, true).pose();
      const float forward[3] = {pose.rotation(2), pose.rotation(5), pose.rotation(8)};
      const float centre[3] = {pose.translation().x(), pose.translation().y(), pose.translation().z()};
      int axis = 0;
      for (int a = 1; a < 3; ++a) axis = std::fabs(forward[a]) < std::fabs(forward[axis]) ? a : axis;
      float half_max[3] = {1000, 1000, 1000};
      half_max[axis] = centre[axis];
      const Vec3f far_min{500, 500, 500}, world_min{-1000, -1000, -1000}, world_max{1000, 1000, 1000};
      const std::vector<v1::ExploreRequest> resets = {
          box_reset(1, far_min, far_min + Vec3f{1, 1, 1}), box_reset(2, world_min, {half_max[0], half_max[1], half_max[2]}),
          box_reset(3, world_min, world_max), box_reset(4, world_min, world_max)};
      for (const v1::ExploreRequest& reset : resets) {
        viewer->send(reset);
        const uint64_t id = reset.reset().request_id();
        const auto done = viewer->wait_other(
            [id](const v1::ExploreResponse& m) { return m.has_reset_done() && m.reset_done().request_id() == id; }, 20s);
        if (!done) break;
        server_removed.push_back(done->reset_done().removed_blocks());
      }
    }
  }
  feed.release();
  player.join();
  ASSERT_TRUE(paused) << "the session never fused " << kHold << " frames";
  ASSERT_EQ(server_removed.size(), 4u) << "a reset was not answered";
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_EQ(result.resets.size(), 4u);
  EXPECT_EQ(result.resets[0].removed_blocks(), 0u) << "nothing is in view 500 m away";
  EXPECT_GT(result.resets[1].removed_blocks(), 0u);
  EXPECT_GT(result.resets[2].removed_blocks(), 0u) << "the first half-space reset took every visible block";
  EXPECT_EQ(result.resets[3].removed_blocks(), 0u) << "the visible blocks are gone already";
  for (size_t i = 0; i < 4; ++i) {
    if (i > 0) {
      EXPECT_GT(result.resets[i].reset_id(), result.resets[i - 1].reset_id());
    }
    EXPECT_LE(server_removed[i], result.resets[i].removed_blocks());
  }
  viewer->cancel();
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  expect_same_model(*report);
}

TEST_F(ReconstructionTest, MetricsCountFramesBytesAndSessions) {
  start_reconstruction();
  const size_t frames = scaled_frames(20);
  const auto feed = seven_scenes_feed(frames, 5);
  const capture::PlayResult result = capture::play(*feed, channel_, fast_play("metrics"));
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(eventually([&] { return reconstruction_->active_sessions() == 0; }));
  const std::string text = http_get("127.0.0.1", reconstruction_->metrics_port(), "/metrics").body;
  EXPECT_EQ(prometheus_value(text, "slamcast_reconstruction_frames_total", "state=\"received\""), static_cast<double>(frames));
  EXPECT_EQ(prometheus_value(text, "slamcast_reconstruction_frames_total", "state=\"fused\""), static_cast<double>(frames));
  EXPECT_GT(prometheus_value(text, "slamcast_reconstruction_sent_bytes_total").value_or(0), 1000.0);
  EXPECT_GT(prometheus_value(text, "slamcast_reconstruction_sent_blocks_total").value_or(0), 100.0);
  EXPECT_EQ(prometheus_value(text, "slamcast_reconstruction_sessions", "device=\"cpu\""), 0.0);
  for (const char* stage : {"wait", "decode", "integrate", "fuse"}) {
    EXPECT_EQ(prometheus_value(text, "slamcast_reconstruction_stage_seconds_count", std::string("stage=\"") + stage + "\""),
              static_cast<double>(frames))
        << stage;
  }
  EXPECT_GT(prometheus_value(text, "slamcast_reconstruction_ack_latency_seconds_count").value_or(0), 0.0);
}

// ---- TLS and the bearer token on the Ingest uplink ------------------------------------------

struct TlsFiles {
  TempDir dir;
  std::string cert, key, token;
  std::string secret, ingest_token;  // a token secret and an ingest token it signed
  // Mutual TLS: the CA model servers trust for client certificates, and one it signed.
  CertificateAuthority client_ca{"reconstruction CA"};
  std::string client_roots, client_cert, client_key;
  TlsFiles() {
    const Certificate certificate = make_self_signed_certificate();  // localhost and 127.0.0.1
    cert = dir.write("model-server.crt", certificate.cert_pem);
    key = dir.write("model-server.key", certificate.key_pem);
    client_roots = dir.write("client-ca.crt", client_ca.cert_pem());
    const Certificate client = client_ca.issue("reconstruction-0");
    client_cert = dir.write("reconstruction.crt", client.cert_pem);
    client_key = dir.write("reconstruction.key", client.key_pem);
    token = dir.write("token", "  ingest-token-1\n");
    const rpc::TokenSecret signing(rpc::TokenSecret::generate());
    secret = dir.write("secret", signing.bytes() + "\n");
    ingest_token = dir.write(
        "ingest-token", rpc::mint_token(signing, rpc::make_claims("*", rpc::Role::kIngest, std::chrono::hours(1))) + "\n");
  }
};

// Over mutual TLS (real handshakes: the reconstruction checks the model server's certificate,
// the model server requires the reconstruction's and admits only reconstruction identities to
// Ingest) with an ingest token that the model server checks, the model server still ends with
// exactly the reconstruction's model.
TEST_F(ReconstructionTest, MutualTlsUplinkDeliversTheWholeModel) {
  TlsFiles files;
  model_server_.reset();
  model_server::ServerConfig tls = test_config();
  tls.flags.server.tls_cert_file = files.cert;
  tls.flags.server.tls_key_file = files.key;
  tls.flags.server.tls_client_ca_file = files.client_roots;
  tls.flags.server.tls_client_allow = {"slamcast.v1.Ingest=cn:reconstruction-*"};
  tls.ingest_token_secret_file = files.secret;
  model_server_ = std::make_unique<model_server::ModelServer>(tls);
  model_server_->start();
  const auto ingest_status = [](const rpc::ChannelOptions& options) {
    auto stub = v1::Ingest::NewStub(rpc::make_channel(options));
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + 10s);
    v1::IngestResponse response;
    auto stream = stub->Stream(&context);
    stream->WritesDone();
    while (stream->Read(&response)) {
    }
    return stream->Finish();
  };
  // It does require a client certificate: without one, a call fails at the handshake.
  rpc::ChannelOptions anonymous;
  anonymous.target = "127.0.0.1:" + std::to_string(model_server_->port());
  anonymous.tls = true;
  anonymous.tls_ca_file = files.cert;
  anonymous.tls_server_name = "localhost";
  grpc::Status status = ingest_status(anonymous);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << status.error_message();
  // Another identity of the same client CA may not ingest.
  const Certificate gateway = files.client_ca.issue("gateway-0");
  rpc::ChannelOptions other_identity = anonymous;
  other_identity.tls_cert_file = files.dir.write("gateway.crt", gateway.cert_pem);
  other_identity.tls_key_file = files.dir.write("gateway.key", gateway.key_pem);
  status = ingest_status(other_identity);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::PERMISSION_DENIED) << status.error_message();

  reconstruction::ReconstructionConfig config = reconstruction_config(model_server_->port(), reports_);
  config.model_server_tls.ca_file = files.cert;
  config.model_server_tls.server_name = "localhost";
  config.model_server_tls.cert_file = files.client_cert;
  config.model_server_tls.key_file = files.client_key;
  config.model_server_token_file = files.ingest_token;
  start_reconstruction(std::move(config));
  const auto feed = seven_scenes_feed(scaled_frames(30));
  const capture::PlayResult result = capture::play(*feed, channel_, fast_play("secure"));
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  expect_same_model(*report);
  EXPECT_EQ(report->reconnects, 0u);
}

// Records what arrives at it (method, bearer token) and refuses every call.
class RecordingServer final : public grpc::CallbackGenericService {
 public:
  grpc::ServerGenericBidiReactor* CreateReactor(grpc::GenericCallbackServerContext* context) override {
    {
      std::lock_guard lock(mutex_);
      const auto& metadata = context->client_metadata();
      const auto it = metadata.find("authorization");
      calls_.push_back({context->method(), it == metadata.end() ? "" : std::string(it->second.data(), it->second.size())});
    }
    return new Refusal;
  }
  std::vector<std::pair<std::string, std::string>> calls() {
    std::lock_guard lock(mutex_);
    return calls_;
  }

 private:
  struct Refusal final : grpc::ServerGenericBidiReactor {
    Refusal() {
      SLAMCAST_HAPPENS_BEFORE(this);  // gRPC hands the reactor to another thread (rpc/happens_before.h)
      const rpc::GrpcCode grpc;
      Finish(grpc::Status(grpc::StatusCode::UNAVAILABLE, "recording only"));
    }
    void OnDone() override {
      SLAMCAST_HAPPENS_AFTER(this);
      delete this;
    }
  };
  std::mutex mutex_;
  std::vector<std::pair<std::string, std::string>> calls_;
};

TEST_F(ReconstructionTest, TlsUplinkSendsTheTokenAndChecksTheCertificate) {
  TlsFiles files;
  RecordingServer recorder;
  rpc::ServerOptions options;
  options.listen = "127.0.0.1:0";
  options.announce = false;
  options.tls_cert_file = files.cert;
  options.tls_key_file = files.key;
  rpc::ServerRunner server(options);
  server.add_generic_service(&recorder);
  server.start();

  const auto capture_once = [&](reconstruction::ReconstructionConfig config, const std::string& scene) {
    config.welcome_timeout = std::chrono::milliseconds(200);
    start_reconstruction(std::move(config));
    auto play = fast_play(scene);
    play.complete_timeout = std::chrono::seconds(1);
    const auto feed = seven_scenes_feed(2);
    std::jthread player([&] { capture::play(*feed, channel_, play); });
    std::this_thread::sleep_for(1500ms);  // hello, frames, a few connection attempts
    reconstruction_.reset();              // stops the session that cannot deliver
    player.join();
  };

  // Trusted certificate: calls arrive with the token.
  reconstruction::ReconstructionConfig trusted = reconstruction_config(server.port(), reports_);
  trusted.model_server_tls.ca_file = files.cert;
  trusted.model_server_token_file = files.token;
  capture_once(trusted, "tokens");
  const auto calls = recorder.calls();
  ASSERT_FALSE(calls.empty()) << "no Ingest call reached the TLS server";
  for (const auto& [method, authorization] : calls) {
    EXPECT_EQ(method, "/slamcast.v1.Ingest/Stream");
    EXPECT_EQ(authorization, "Bearer ingest-token-1");
  }

  // Another CA, or plaintext: the handshake fails, no call arrives.
  TlsFiles other;
  reconstruction::ReconstructionConfig untrusted = reconstruction_config(server.port(), reports_);
  untrusted.model_server_tls.ca_file = other.cert;
  capture_once(untrusted, "untrusted");
  reconstruction::ReconstructionConfig plaintext = reconstruction_config(server.port(), reports_);
  capture_once(plaintext, "plaintext");
  EXPECT_EQ(recorder.calls().size(), calls.size());
  server.shutdown();
}

TEST_F(ReconstructionTest, UplinkSettingsAreCheckedAtStart) {
  TlsFiles files;
  const auto expect_invalid = [&](const std::function<void(reconstruction::ReconstructionConfig&)>& change,
                                  const std::string& words) {
    reconstruction::ReconstructionConfig config = reconstruction_config(model_server_->port(), reports_);
    change(config);
    try {
      reconstruction::ReconstructionServer server(config);
      FAIL() << "accepted; expected '" << words << "'";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
      EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
    }
  };
  expect_invalid([&](auto& c) { c.cuda_wait = "busy"; }, "--cuda-wait must be auto, spin, yield or block");
  expect_invalid([&](auto& c) { c.model_server_token_file = files.dir.path() + "/missing"; },
                 "--model-server-token-file: cannot read");
  const std::string blank = files.dir.write("blank", " \n");
  expect_invalid([&](auto& c) { c.model_server_token_file = blank; }, "is empty");
  expect_invalid([&](auto& c) { c.model_server_tls.ca_file = files.dir.path() + "/missing.pem"; },
                 "--model-server-tls-ca: cannot read");
  expect_invalid([&](auto& c) { c.model_server_tls.server_name = "model-server"; }, "needs --model-server-tls");
  expect_invalid([&](auto& c) { c.model_server_tls.cert_file = files.client_cert; }, "go together");
  expect_invalid([&](auto& c) { c.model_server_tls.key_file = files.client_key; }, "go together");
  expect_invalid(
      [&](auto& c) {
        c.model_server_tls.cert_file = files.dir.path() + "/missing.crt";
        c.model_server_tls.key_file = files.client_key;
      },
      "--model-server-tls-cert: cannot read");
  expect_invalid(
      [&](auto& c) {
        c.model_server_tls.cert_file = files.client_cert;
        c.model_server_tls.key_file = files.key;  // the model server's key, not this certificate's
      },
      "--model-server-tls-key: '" + files.key + "' is not the key of the certificate");
  expect_invalid([&](auto& c) { c.model_server_tls.ca_file = files.token; }, "--model-server-tls-ca: '" + files.token +
                                                                             "' holds no PEM certificate");
  // A client certificate implies TLS (the server name needs nothing else).
  reconstruction::ReconstructionConfig implied = reconstruction_config(model_server_->port(), reports_);
  implied.model_server_tls.cert_file = files.client_cert;
  implied.model_server_tls.key_file = files.client_key;
  implied.model_server_tls.server_name = "localhost";
  EXPECT_NO_THROW(implied.validate());
  EXPECT_TRUE(implied.model_server_tls.used());
}

}  // namespace
}  // namespace slamcast::test
