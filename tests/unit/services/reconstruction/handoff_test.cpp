// Handoffs after captures: the model-server replicas change (the backends file the reconstruction
// service and the model servers follow is replaced, as a mounted ConfigMap is), and the scene of
// a capture that is over, or the copy a live capture left behind when it moved, goes to the
// scene's owner; the old holder deletes its copy. Real servers on loopback with data
// directories, 7-Scenes frames.

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <thread>

#include "fixture.h"
#include "slamcast/rpc/routing.h"

namespace slamcast::test {
namespace {

namespace fs = std::filesystem;
constexpr float kCaptureVoxel = 0.01f;

class CaptureHandoffTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(seven_scenes())) << "no " << seven_scenes()
                                            << " (the 7-Scenes test data; set SLAMCAST_DATA_DIR, CI has it)";
    backends_ = files_.path() + "/model-servers";
    peers_ = backends_;
  }

  // A model server on `port` (0: a free one) with its data directory, following peers_ (or
  // without a ring).
  std::unique_ptr<model_server::ModelServer> start_model_server(const std::string& data_dir, int port = 0,
                                                                bool with_ring = true) {
    auto config = test_config(data_dir);
    config.flags.server.listen = "127.0.0.1:" + std::to_string(port);
    if (with_ring) {
      config.peers = "file:" + peers_;
      config.resolve_interval = std::chrono::milliseconds(50);
      config.handoff_interval = std::chrono::milliseconds(100);
    }
    auto server = std::make_unique<model_server::ModelServer>(config);
    server->start();
    return server;
  }
  static std::string address(const model_server::ModelServer& server) {
    return "127.0.0.1:" + std::to_string(server.port());
  }

  // Replaces a list file (a new file renamed over the old one).
  static void write_list(const std::string& path, const std::vector<const model_server::ModelServer*>& servers) {
    {
      std::ofstream out(path + ".new");
      for (const auto* server : servers) out << address(*server) << "\n";
    }
    fs::rename(path + ".new", path);
  }
  void set_backends(const std::vector<const model_server::ModelServer*>& servers) { write_list(backends_, servers); }

  void start_reconstruction() {
    auto config = reconstruction_config(0, reports_);
    config.model_server = "file:" + backends_;
    config.resolve_interval = std::chrono::milliseconds(50);
    reconstruction_ = std::make_unique<reconstruction::ReconstructionServer>(std::move(config));
    reconstruction_->start();
    channel_ = channel_to(reconstruction_->port());
  }

  double fused() {
    const std::string text = http_get("127.0.0.1", reconstruction_->metrics_port(), "/metrics").body;
    return prometheus_value(text, "slamcast_reconstruction_frames_total", "state=\"fused\"").value_or(0);
  }
  double migrations() {
    const std::string text = http_get("127.0.0.1", reconstruction_->metrics_port(), "/metrics").body;
    return prometheus_value(text, "slamcast_reconstruction_migrations_total").value_or(0);
  }

  // A scene that A owns alone and B owns once both are replicas.
  std::string scene_moving_to_b() const {
    const rpc::HashRing both({address(*a_), address(*b_)});
    for (int i = 0;; ++i) {
      const std::string scene = "handed-" + std::to_string(i);
      if (both.owner(scene) == address(*b_)) return scene;
    }
  }

  // Plays `frames` into the scene through the reconstruction and returns its report.
  reconstruction::SessionReport capture(const std::string& scene, std::unique_ptr<capture::FrameFeed> frames) {
    const auto result = capture::play(*frames, channel_, fast_play(scene, kCaptureVoxel));
    EXPECT_TRUE(result.status.ok()) << result.status.error_message();
    EXPECT_TRUE(result.complete);
    const auto report = reports_.wait(result.accepted.session_id());
    if (!report) {
      ADD_FAILURE() << "no report";
      return {};
    }
    EXPECT_TRUE(report->complete) << report->error;
    return *report;
  }

  // The copy left the server: memory and data directory.
  static bool gone(model_server::ModelServer& server, const std::string& data_dir, const std::string& scene) {
    return !server.scenes().find(scene) && !fs::exists(fs::path(data_dir) / "scenes" / scene);
  }

  static std::shared_ptr<Viewer> viewer_on(model_server::ModelServer& server, const std::string& scene) {
    auto viewer = std::make_shared<Viewer>();
    viewer->open(channel_to(server.port()), scene);
    return viewer->welcome() ? viewer : nullptr;
  }

  static void expect_moved(Viewer& viewer) {
    if (!eventually([&] { return viewer.ended(); }, 20s)) {
      viewer.cancel();
      FAIL() << "the old holder's viewer was not told";
    }
    const grpc::Status status = viewer.wait();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << status.error_message();
    EXPECT_NE(status.error_message().find("scene moved"), std::string::npos) << status.error_message();
  }

  // `server` holds exactly the capture's final model.
  static void expect_model(const reconstruction::SessionReport& report, model_server::ModelServer& server) {
    const TsdfMap ours = to_map(report.blocks);
    const TsdfMap theirs = model_server_blocks(server, report.scene_id);
    EXPECT_GT(ours.size(), 100u);
    EXPECT_EQ(ours.size(), theirs.size());
    EXPECT_EQ(difference(ours, theirs), "");
  }

  static double metric(model_server::ModelServer& server, const std::string& name) {
    return metric_value(server, name);
  }

  TempDir files_, data_a_, data_b_;
  std::string backends_, peers_;
  Reports reports_;
  std::unique_ptr<model_server::ModelServer> a_, b_;
  std::unique_ptr<reconstruction::ReconstructionServer> reconstruction_;
  std::shared_ptr<grpc::Channel> channel_;
};

// A capture ends on A; scale-out gives its scene to B. B ends with exactly A's model, block for
// block (also after a restart from its data directory); A's copy is gone from memory and disk,
// A's viewers were sent away, and a viewer of B gets the whole model.
TEST_F(CaptureHandoffTest, AnEndedCaptureMovesToItsNewOwner) {
  a_ = start_model_server(data_a_.path());
  b_ = start_model_server(data_b_.path());
  const std::string scene = scene_moving_to_b();
  set_backends({a_.get()});
  start_reconstruction();
  const auto report = capture(scene, seven_scenes_feed(30));
  expect_model(report, *a_);
  const TsdfMap at_a = model_server_blocks(*a_, scene);
  const auto old_viewer = viewer_on(*a_, scene);
  ASSERT_TRUE(old_viewer);

  set_backends({a_.get(), b_.get()});
  ASSERT_TRUE(eventually([&] { return gone(*a_, data_a_.path(), scene); }, 30s)) << "A kept its copy";
  EXPECT_EQ(difference(at_a, model_server_blocks(*b_, scene)), "");
  expect_model(report, *b_);
  expect_moved(*old_viewer);
  EXPECT_EQ(metric(*a_, "slamcast_model_server_handoffs_completed_total"), 1.0);
  EXPECT_EQ(metric(*a_, "slamcast_model_server_copies_dropped_total"), 1.0);
  EXPECT_EQ(metric(*b_, "slamcast_model_server_handoffs_received_total"), 1.0);
  EXPECT_EQ(migrations(), 0.0);

  auto viewer = viewer_on(*b_, scene);
  ASSERT_TRUE(viewer);
  ASSERT_TRUE(viewer->sync());
  EXPECT_EQ(difference(convert_model(to_map(report.blocks)), viewer->model()), "");
  viewer->cancel();

  const int port = b_->port();
  b_->shutdown();
  b_.reset();
  b_ = start_model_server(data_b_.path(), port);
  expect_model(report, *b_);
}

// After the ring changed, a new capture of the scene runs on B while A (whose ring lagged)
// still holds the older model: A's handoff is turned away while the capture streams and refused
// after it; B keeps exactly the new capture's model and A drops its copy.
TEST_F(CaptureHandoffTest, ACaptureRestartedOnTheNewOwnerIsNeverOverwritten) {
  peers_ = files_.path() + "/model-server-peers";
  a_ = start_model_server(data_a_.path());
  b_ = start_model_server(data_b_.path());
  const std::string scene = scene_moving_to_b();
  set_backends({a_.get()});
  write_list(peers_, {a_.get()});
  start_reconstruction();
  capture(scene, seven_scenes_feed(20));
  ASSERT_TRUE(a_->scenes().find(scene));

  // New captures go to B; the model servers still see the old ring.
  set_backends({a_.get(), b_.get()});
  std::this_thread::sleep_for(300ms);  // the reconstruction read the new list
  constexpr size_t kHold = 10;
  HeldFeed feed(seven_scenes_feed(25, 2), kHold);
  capture::PlayResult result;
  std::thread player([&] { result = capture::play(feed, channel_, fast_play(scene, kCaptureVoxel)); });
  bool steps = eventually([&] { return fused() >= 20.0 + kHold; }, 40s);
  steps = steps && b_->scenes().find(scene) != nullptr;
  if (steps) write_list(peers_, {a_.get(), b_.get()});
  // While the capture streams into B, A's copy is not taken.
  steps = steps && eventually([&] { return metric(*a_, "slamcast_model_server_handoffs_failed_total") >= 1.0; }, 20s);
  const bool kept_meanwhile = a_->scenes().find(scene) != nullptr;
  feed.release();
  player.join();

  ASSERT_TRUE(steps) << "the second capture did not run on B while A tried its handoff";
  EXPECT_TRUE(kept_meanwhile);
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  ASSERT_TRUE(eventually([&] { return gone(*a_, data_a_.path(), scene); }, 30s)) << "A kept its older copy";
  expect_model(*report, *b_);
  EXPECT_EQ(metric(*a_, "slamcast_model_server_handoffs_refused_total"), 1.0);
  EXPECT_EQ(metric(*a_, "slamcast_model_server_handoffs_completed_total"), 0.0);
  EXPECT_EQ(metric(*b_, "slamcast_model_server_handoffs_received_total"), 0.0);
}

// A live capture moves from A to B (scale-out) and ends there: the copy it left on A is
// deleted once B holds the finished model (A's handoff is refused as older), and B keeps
// exactly the reconstruction's model.
TEST_F(CaptureHandoffTest, ALiveMigrationLeavesNoCopyBehind) {
  a_ = start_model_server(data_a_.path());
  b_ = start_model_server(data_b_.path());
  const std::string scene = scene_moving_to_b();
  set_backends({a_.get()});
  start_reconstruction();
  constexpr size_t kFrames = 60;
  size_t held = 10;
  HeldFeed feed(seven_scenes_feed(kFrames), held);
  capture::PlayResult result;
  std::thread player([&] { result = capture::play(feed, channel_, fast_play(scene, kCaptureVoxel)); });
  bool steps = eventually([&] { return fused() == static_cast<double>(held); }, 40s);
  // Frame by frame until A holds part of the model (blocks that left the camera's view).
  auto a_has_blocks = [&] {
    const auto at_a = a_->scenes().find(scene);
    return at_a && at_a->tsdf_block_count() > 0;
  };
  while (steps && !eventually(a_has_blocks, 100ms) && held < kFrames - 10) {
    held += 2;
    feed.release(held);
    steps = eventually([&] { return fused() == static_cast<double>(held); }, 20s);
  }
  steps = steps && a_has_blocks();
  const auto old_viewer = steps ? viewer_on(*a_, scene) : nullptr;
  if (steps) set_backends({a_.get(), b_.get()});
  steps = steps && eventually([&] { return migrations() == 1.0; }, 20s);
  // The capture streams into B: A keeps its copy meanwhile.
  if (steps) std::this_thread::sleep_for(500ms);
  const bool kept_meanwhile = a_->scenes().find(scene) != nullptr;
  feed.release();
  player.join();

  ASSERT_TRUE(steps) << "the capture did not move";
  ASSERT_TRUE(old_viewer);
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  ASSERT_TRUE(eventually([&] { return gone(*a_, data_a_.path(), scene); }, 30s)) << "A kept the leftover copy";
  expect_model(*report, *b_);
  expect_moved(*old_viewer);
  EXPECT_TRUE(kept_meanwhile) << "A dropped its copy before the capture ended on B";
  EXPECT_EQ(metric(*a_, "slamcast_model_server_copies_dropped_total"), 1.0);
  EXPECT_EQ(metric(*a_, "slamcast_model_server_handoffs_refused_total"), 1.0);
  EXPECT_EQ(metric(*a_, "slamcast_model_server_handoffs_completed_total"), 0.0);
}

// B holds a stale copy of the scene at another voxel size (an earlier capture): the capture that
// migrates there announces its clear, so B takes it and re-creates the scene at the capture's
// voxel size (kept across a restart) instead of failing the session.
TEST_F(CaptureHandoffTest, AStaleCopyAtAnotherVoxelSizeDoesNotFailTheMigration) {
  // Without rings: this is about the migration alone.
  a_ = start_model_server(data_a_.path(), 0, false);
  b_ = start_model_server(data_b_.path(), 0, false);
  const std::string scene = scene_moving_to_b();
  {
    auto stale = std::make_shared<IngestClient>();
    stale->open(channel_to(b_->port()), scene, "earlier-capture", 2 * kCaptureVoxel, 12 * kCaptureVoxel);
    ASSERT_TRUE(stale->welcome());
    uint64_t sequence = 0;
    for (const auto& batch : record_batches(make_model(3, true), 200)) {
      stale->send_blocks(++sequence, batch, codec::CodecId::kTsdfShuffleZstd);
    }
    stale->send_end(++sequence);
    ASSERT_TRUE(stale->wait_ack(sequence));
    stale->writes_done();
    ASSERT_TRUE(stale->wait().ok());
  }
  set_backends({a_.get()});
  start_reconstruction();
  constexpr size_t kHold = 12;
  HeldFeed feed(seven_scenes_feed(25), kHold);
  capture::PlayResult result;
  std::thread player([&] { result = capture::play(feed, channel_, fast_play(scene, kCaptureVoxel)); });
  bool steps = eventually([&] { return fused() == static_cast<double>(kHold); }, 40s);
  if (steps) set_backends({a_.get(), b_.get()});
  steps = steps && eventually([&] { return migrations() == 1.0; }, 20s);
  feed.release();
  player.join();

  ASSERT_TRUE(steps) << "the capture did not move";
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  ASSERT_TRUE(report->complete) << report->error;
  expect_model(*report, *b_);
  EXPECT_EQ(b_->scenes().find(scene)->voxel_size(), kCaptureVoxel);
  const int port = b_->port();
  b_->shutdown();
  b_.reset();
  b_ = start_model_server(data_b_.path(), port, false);
  expect_model(*report, *b_);
  EXPECT_EQ(b_->scenes().find(scene)->voxel_size(), kCaptureVoxel);
}

}  // namespace
}  // namespace slamcast::test
