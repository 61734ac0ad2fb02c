// Scene migration: the model-server replicas of a running capture change (the backends file the
// reconstruction service follows is replaced, as a mounted ConfigMap is), so the consistent-hash
// ring gives the scene to another model server. The session moves its uplink there; the new
// owner ends with exactly the reconstruction's model, whatever it held of the scene before, and
// the old owner's viewers are told the scene moved. Real servers on loopback, 7-Scenes frames.

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <thread>

#include "fixture.h"
#include "slamcast/rpc/proto_convert.h"
#include "slamcast/rpc/routing.h"

namespace slamcast::test {
namespace {

constexpr float kCaptureVoxel = 0.01f;

class MigrationTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(std::filesystem::exists(seven_scenes()))
        << "no " << seven_scenes() << " (the 7-Scenes test data; set SLAMCAST_DATA_DIR, CI has it)";
    a_ = start_model_server(data_a_.path());
    b_ = start_model_server(data_b_.path());
    backends_ = files_.path() + "/model-servers";
  }

  static std::unique_ptr<model_server::ModelServer> start_model_server(const std::string& data_dir) {
    auto server = std::make_unique<model_server::ModelServer>(test_config(data_dir));
    server->start();
    return server;
  }
  static std::string address(const model_server::ModelServer& server) {
    return "127.0.0.1:" + std::to_string(server.port());
  }

  // Replaces the backends file (a new file renamed over the old one, as a ConfigMap update).
  void set_backends(const std::vector<const model_server::ModelServer*>& servers) {
    {
      std::ofstream out(backends_ + ".new");
      out << "# model-server replicas\n";
      for (const auto* server : servers) out << address(*server) << "\n";
    }
    std::filesystem::rename(backends_ + ".new", backends_);
  }

  void start_reconstruction() {
    auto config = reconstruction_config(0, reports_);
    config.model_server = "file:" + backends_;
    config.resolve_interval = std::chrono::milliseconds(50);
    reconstruction_ = std::make_unique<reconstruction::ReconstructionServer>(std::move(config));
    reconstruction_->start();
    channel_ = channel_to(reconstruction_->port());
  }

  double metric(const std::string& name, const std::string& labels = "") {
    const std::string text = http_get("127.0.0.1", reconstruction_->metrics_port(), "/metrics").body;
    return prometheus_value(text, name, labels).value_or(0);
  }
  double fused() { return metric("slamcast_reconstruction_frames_total", "state=\"fused\""); }
  double migrations() { return metric("slamcast_reconstruction_migrations_total"); }

  // A scene that A owns alone and B owns once both are replicas.
  std::string scene_moving_to_b() const {
    const rpc::HashRing both({address(*a_), address(*b_)});
    for (int i = 0;; ++i) {
      const std::string scene = "moving-" + std::to_string(i);
      if (both.owner(scene) == address(*b_)) return scene;
    }
  }

  // What an earlier capture of the scene left on `server` (same voxel size and truncation).
  static void seed(model_server::ModelServer& server, const std::string& scene, const TsdfMap& model) {
    auto client = std::make_shared<IngestClient>();
    client->open(channel_to(server.port()), scene, "earlier-capture", kCaptureVoxel,
                 reconstruction::ReconstructionConfig::kDefaultTruncationVoxels * kCaptureVoxel);
    ASSERT_TRUE(client->welcome());
    uint64_t sequence = 0;
    for (const auto& batch : record_batches(model, 200)) client->send_blocks(++sequence, batch, codec::CodecId::kTsdfShuffleZstd);
    client->send_end(++sequence);
    ASSERT_TRUE(client->wait_ack(sequence));
    client->writes_done();
    EXPECT_TRUE(client->wait().ok());
  }

  // The capture ended complete and `server` holds exactly its final model.
  static void expect_model(const reconstruction::SessionReport& report, model_server::ModelServer& server) {
    ASSERT_TRUE(report.complete) << report.error;
    const TsdfMap ours = to_map(report.blocks);
    const TsdfMap theirs = model_server_blocks(server, report.scene_id);
    EXPECT_GT(ours.size(), 100u);
    EXPECT_EQ(ours.size(), theirs.size());
    EXPECT_EQ(difference(ours, theirs), "");
  }

  // Blocks of `stale` that the final model does not have: what only a clear removes.
  static size_t left_out(const TsdfMap& stale, const reconstruction::SessionReport& report) {
    const TsdfMap ours = to_map(report.blocks);
    size_t count = 0;
    for (const auto& [key, block] : stale) count += ours.count(key) == 0;
    return count;
  }

  // Opens a viewer of the scene on `server`; nullptr unless welcomed.
  static std::shared_ptr<Viewer> viewer_on(model_server::ModelServer& server, const std::string& scene) {
    if (!eventually([&] { return server.scenes().find(scene) != nullptr; }, 20s)) return nullptr;
    auto viewer = std::make_shared<Viewer>();
    viewer->open(channel_to(server.port()), scene);
    return viewer->welcome() ? viewer : nullptr;
  }

  // The viewer's call ended with the moved status.
  static void expect_moved(Viewer& viewer) {
    if (!eventually([&] { return viewer.ended(); }, 20s)) {
    viewer.cancel();
    FAIL() << "the old owner's viewer was not told";
  }
    const grpc::Status status = viewer.wait();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << status.error_message();
    EXPECT_NE(status.error_message().find("scene moved"), std::string::npos) << status.error_message();
  }

  TempDir files_, data_a_, data_b_;
  std::string backends_;
  Reports reports_;
  std::unique_ptr<model_server::ModelServer> a_, b_;
  std::unique_ptr<reconstruction::ReconstructionServer> reconstruction_;
  std::shared_ptr<grpc::Channel> channel_;
};

// Scale-out mid-capture: B joins, the scene moves from A to B. B held a stale copy of the scene
// (persisted by an earlier capture): it ends with exactly the reconstruction's model, also after
// a restart from its data directory; a reset made through B after the move counts; A keeps its
// copy but ends its viewers' calls with UNAVAILABLE and refuses new ones.
TEST_F(MigrationTest, ScaleOutMovesTheSceneMidCapture) {
  const std::string scene = scene_moving_to_b();
  const TsdfMap stale = make_model(3, true);
  seed(*b_, scene, stale);
  set_backends({a_.get()});
  start_reconstruction();

  constexpr size_t kHold = 25;
  HeldFeed feed(seven_scenes_feed(50), kHold);
  capture::PlayResult result;
  std::thread player([&] { result = capture::play(feed, channel_, fast_play(scene, kCaptureVoxel)); });
  const bool paused = eventually([&] { return fused() == static_cast<double>(kHold); }, 40s);
  const auto old_viewer = paused ? viewer_on(*a_, scene) : nullptr;

  set_backends({a_.get(), b_.get()});
  const bool moved = eventually([&] { return migrations() == 1.0; }, 20s);

  // A reset through the new owner reaches the capture (retried until B knows the capture).
  std::optional<v1::ExploreResponse> reset_done;
  if (moved) {
    auto viewer = viewer_on(*b_, scene);
    for (uint64_t id = 1; viewer && !reset_done && id < 100; ++id) {
      v1::ExploreRequest reset;
      reset.mutable_reset()->set_request_id(id);
      auto* box = reset.mutable_reset()->mutable_region()->mutable_box();
      rpc::to_proto(Vec3f{-100, -100, -100}, *box->mutable_min());
      rpc::to_proto(Vec3f{100, 100, 100}, *box->mutable_max());
      viewer->send(reset);
      const auto answer = viewer->wait_other(
          [id](const v1::ExploreResponse& m) {
            return (m.has_reset_done() && m.reset_done().request_id() == id) ||
                   (m.has_error() && m.error().request_id() == id);
          },
          10s);
      if (answer && answer->has_reset_done()) {
        reset_done = answer;
      } else {
        std::this_thread::sleep_for(100ms);
      }
    }
    if (viewer) viewer->cancel();
  }
  feed.release();
  player.join();

  ASSERT_TRUE(paused) << "the session never fused " << kHold << " frames";
  ASSERT_TRUE(old_viewer) << "no viewer on the old owner";
  ASSERT_TRUE(moved) << "the session did not move";
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  ASSERT_TRUE(reset_done) << "the reset through the new owner was not answered";
  ASSERT_EQ(result.resets.size(), 1u);
  EXPECT_GT(result.resets[0].removed_blocks(), 0u);

  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  expect_model(*report, *b_);
  EXPECT_GT(left_out(stale, *report), 0u) << "the stale copy must hold blocks the capture does not have";
  EXPECT_EQ(migrations(), 1.0);

  expect_moved(*old_viewer);
  auto late_viewer = std::make_shared<Viewer>();
  late_viewer->open(channel_to(a_->port()), scene);
  if (late_viewer->welcome(5s)) {
    ADD_FAILURE() << "the old owner welcomed a viewer of the scene that moved";
    late_viewer->cancel();
  }
  EXPECT_EQ(late_viewer->wait().error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_TRUE(a_->scenes().find(scene)) << "the old owner keeps its copy";

  // The clear is in B's log: recovery gives the same model.
  b_->shutdown();
  b_.reset();
  auto recovered = start_model_server(data_b_.path());
  expect_model(*report, *recovered);
}

// The ring changes and changes back (A -> B -> A): A, which held the scene before the capture
// and during its first stay, ends with exactly the reconstruction's model; each old owner's
// viewers are told, and A serves viewers again once the capture is back.
TEST_F(MigrationTest, RingChangesBackAndForth) {
  const std::string scene = scene_moving_to_b();
  const TsdfMap stale = make_model(4, true);
  seed(*a_, scene, stale);
  set_backends({a_.get()});
  start_reconstruction();

  HeldFeed feed(seven_scenes_feed(45), 15);
  capture::PlayResult result;
  std::thread player([&] { result = capture::play(feed, channel_, fast_play(scene, kCaptureVoxel)); });
  bool steps = eventually([&] { return fused() == 15.0; }, 40s);
  const auto viewer_a = steps ? viewer_on(*a_, scene) : nullptr;
  steps = steps && viewer_a;
  if (steps) set_backends({a_.get(), b_.get()});
  steps = steps && eventually([&] { return migrations() == 1.0; }, 20s);
  const auto viewer_b = steps ? viewer_on(*b_, scene) : nullptr;
  steps = steps && viewer_b;
  // While the capture is at B, A keeps what it had (the seed and the first stay).
  const auto kept = a_->scenes().find(scene);
  const size_t kept_blocks = kept ? kept->tsdf_block_count() : 0;
  if (steps) feed.release(30);
  steps = steps && eventually([&] { return fused() == 30.0; }, 40s);
  if (steps) set_backends({a_.get()});
  steps = steps && eventually([&] { return migrations() == 2.0; }, 20s);
  // Back at A: new viewers are welcome again once the capture claimed the scene there.
  const bool welcome_again = steps && eventually(
                                          [&] {
                                            auto viewer = std::make_shared<Viewer>();
                                            viewer->open(channel_to(a_->port()), scene);
                                            const bool ok = viewer->welcome(2s).has_value();
                                            viewer->cancel();
                                            return ok;
                                          },
                                          20s);
  feed.release();
  player.join();

  ASSERT_TRUE(steps) << "the capture did not move A -> B -> A";
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  EXPECT_TRUE(welcome_again) << "A refused viewers after the capture came back";
  EXPECT_GE(kept_blocks, stale.size()) << "the old owner dropped its copy";
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  expect_model(*report, *a_);
  EXPECT_GT(left_out(stale, *report), 0u) << "the stale copy must hold blocks the capture does not have";
  EXPECT_EQ(report->frames_fused, 45u);
  expect_moved(*viewer_a);
  expect_moved(*viewer_b);
}

// A scale-in while the capture's last blocks are being flushed: A is gone (its end of scene can
// never become durable), the ring drops it, and the flush starts over at B, which then holds
// exactly the reconstruction's model.
TEST_F(MigrationTest, MoveDuringTheEndOfCaptureFlush) {
  const std::string scene = scene_moving_to_b();
  set_backends({a_.get()});
  start_reconstruction();

  constexpr size_t kFrames = 30;
  HeldFeed feed(seven_scenes_feed(kFrames), kFrames - 1);
  capture::PlayResult result;
  std::thread player([&] { result = capture::play(feed, channel_, fast_play(scene, kCaptureVoxel)); });
  bool ready = eventually([&] { return fused() == static_cast<double>(kFrames - 1); }, 40s);
  if (ready) a_->shutdown();
  feed.release();
  ready = ready && eventually([&] { return fused() == static_cast<double>(kFrames); }, 20s);
  std::this_thread::sleep_for(300ms);  // EndOfCapture is in; the flush waits for A
  const bool waiting = reports_.size() == 0;
  set_backends({b_.get()});
  player.join();

  ASSERT_TRUE(ready);
  EXPECT_TRUE(waiting) << "the session ended without a model server";
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  expect_model(*report, *b_);
  EXPECT_EQ(migrations(), 1.0);
}

}  // namespace
}  // namespace slamcast::test
