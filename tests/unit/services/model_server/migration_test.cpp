// The model server's side of scene migration: ClearScene deletes every stored block (viewers
// are told, the log keeps it across a restart); SceneMoved ends the scene's Explore calls with
// UNAVAILABLE and refuses new ones until a capture claims the scene here again.

#include <gtest/gtest.h>

#include "support.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

// Streams `model` as `source` from sequence `first` on; returns the last sequence number.
uint64_t stream_model(IngestClient& client, const TsdfMap& model, uint64_t first) {
  uint64_t sequence = first;
  for (const auto& batch : record_batches(model, 100)) client.send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
  return sequence - 1;
}

TEST(SceneMigration, ClearSceneLeavesExactlyWhatFollows) {
  const TempDir dir;
  const TsdfMap stale = make_model(5, true);
  const TsdfMap fresh = make_model(6);
  {
    model_server::ModelServer server(test_config(dir.path()));
    server.start();
    const auto channel = channel_to(server.port());
    // An earlier capture's model, which a viewer has.
    auto earlier = std::make_shared<IngestClient>();
    earlier->open(channel, "moving", "earlier");
    ASSERT_TRUE(earlier->welcome());
    const uint64_t last = stream_model(*earlier, stale, 1);
    earlier->send_end(last + 1);
    ASSERT_TRUE(earlier->wait_ack(last + 1));
    earlier->writes_done();
    ASSERT_TRUE(earlier->wait().ok());
    auto viewer = std::make_shared<Viewer>();
    viewer->open(channel, "moving");
    ASSERT_TRUE(viewer->welcome());
    ASSERT_TRUE(viewer->sync());
    ASSERT_EQ(difference(convert_model(stale), viewer->model()), "");

    // The capture that moved here clears the scene, then sends its model.
    auto moved_in = std::make_shared<IngestClient>();
    moved_in->open(channel, "moving", "session.moved-1");
    const auto welcome = moved_in->welcome();
    ASSERT_TRUE(welcome);
    EXPECT_EQ(welcome->scene_blocks(), stale.size());
    v1::IngestRequest clear;
    clear.mutable_clear()->set_sequence(1);
    moved_in->send(clear);
    const uint64_t fresh_last = stream_model(*moved_in, fresh, 2);
    ASSERT_TRUE(moved_in->wait_ack(fresh_last));
    EXPECT_EQ(difference(fresh, export_tsdf(channel, "moving")), "");
    ASSERT_TRUE(viewer->sync());
    EXPECT_EQ(difference(convert_model(fresh), viewer->model()), "") << "the viewer still shows the stale blocks";
    EXPECT_GT(viewer->removals_received(), 0u);
    // A resent clear (after a reconnect) is acknowledged and changes nothing.
    moved_in->send(clear);
    ASSERT_TRUE(moved_in->wait_ack(fresh_last));
    EXPECT_EQ(difference(fresh, export_tsdf(channel, "moving")), "");
    moved_in->cancel();
    viewer->cancel();
    server.shutdown();
  }
  // The clear is in the log: recovery ends the same way.
  model_server::ModelServer again(test_config(dir.path()));
  again.start();
  EXPECT_EQ(difference(fresh, export_tsdf(channel_to(again.port()), "moving")), "");
}

TEST(SceneMigration, SceneMovedSendsTheViewersAwayUntilTheCaptureReturns) {
  auto config = test_config();
  config.flags.metrics_listen = "127.0.0.1:0";
  model_server::ModelServer server(config);
  server.start();
  const auto channel = channel_to(server.port());
  const TsdfMap model = make_model(7);
  auto source = ingest(channel, "moving", record_batches(model, 100), 1, "capture");
  auto viewer = std::make_shared<Viewer>();
  viewer->open(channel, "moving");
  ASSERT_TRUE(viewer->welcome());

  v1::IngestRequest moved;
  moved.mutable_moved()->set_new_owner("10.0.0.2:50052");
  source->send(moved);
  source->writes_done();
  EXPECT_TRUE(source->wait().ok());
  if (!eventually([&] { return viewer->ended(); })) viewer->cancel();
  const grpc::Status status = viewer->wait();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_NE(status.error_message().find("scene moved"), std::string::npos) << status.error_message();
  EXPECT_EQ(status.error_message().find("10.0.0.2"), std::string::npos) << "internal addresses stay internal";

  auto late = std::make_shared<Viewer>();
  late->open(channel, "moving");
  if (late->welcome()) {
    ADD_FAILURE() << "a viewer of the scene that moved was welcomed";
    late->cancel();
  }
  EXPECT_EQ(late->wait().error_code(), grpc::StatusCode::UNAVAILABLE);
  // The stored model stays.
  EXPECT_EQ(difference(model, export_tsdf(channel, "moving")), "");
  const std::string text = http_get("127.0.0.1", server.metrics_port(), "/metrics").body;
  EXPECT_EQ(prometheus_value(text, "slamcast_model_server_scenes_moved_total"), 1.0);

  // The capture comes back (the ring changed back): viewers are welcome again.
  auto back = std::make_shared<IngestClient>();
  back->open(channel, "moving", "capture.moved-2");
  ASSERT_TRUE(back->welcome());
  auto again = std::make_shared<Viewer>();
  again->open(channel, "moving");
  ASSERT_TRUE(again->welcome());
  ASSERT_TRUE(again->sync());
  EXPECT_EQ(difference(convert_model(model), again->model()), "");
  again->cancel();
  back->cancel();
}

}  // namespace
}  // namespace slamcast::test
