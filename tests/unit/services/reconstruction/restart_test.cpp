// The model server dies (SIGKILL) in the middle of a capture and comes back with its data
// directory: the reconstruction service reconnects, resends what was not durable, and the
// recovered model equals the reconstruction's.

#include <gtest/gtest.h>

#include <thread>

#include "fixture.h"

namespace slamcast::test {
namespace {

TEST(ModelServerRestart, KilledMidStreamTheFinalModelIsComplete) {
  ASSERT_TRUE(std::filesystem::exists(seven_scenes())) << "no " << seven_scenes() << " (the 7-Scenes test data; set SLAMCAST_DATA_DIR, CI has it)";
  TempDir data;
  ModelServerProcess model_server(data.path(), free_port());
  model_server.start();

  Reports reports;
  auto config = reconstruction_config(model_server.port(), reports);
  config.package_blocks = 64;  // many packages, so that some are in flight at the kill
  config.package_rate = 200;
  reconstruction::ReconstructionServer reconstruction(config);
  reconstruction.start();

  const auto feed = seven_scenes_feed(100);
  auto options = fast_play("restart");
  options.rate = 25;
  capture::PlayResult result;
  std::thread player([&] { result = capture::play(*feed, channel_to(reconstruction.port()), options); });

  // Kill it once packages flow, leave it down for a while (frames keep coming), restart.
  auto ingested = [&] {
    const std::string text = http_get("127.0.0.1", reconstruction.metrics_port(), "/metrics").body;
    return prometheus_value(text, "slamcast_reconstruction_sent_blocks_total").value_or(0);
  };
  ASSERT_TRUE(eventually([&] { return ingested() > 300; }, 30s));
  model_server.kill();
  std::this_thread::sleep_for(1500ms);
  model_server.start();
  player.join();
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  EXPECT_EQ(result.complete->frames_dropped() + result.complete->frames_fused(), 100u);

  const auto report = reports.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  ASSERT_TRUE(report->complete) << report->error;
  EXPECT_GE(report->reconnects, 1u);

  // What the model server recovers from its directory is exactly the reconstruction's model.
  model_server.stop();
  model_server::ModelServer recovered(test_config(data.path()));
  const TsdfMap ours = to_map(report->blocks);
  const TsdfMap theirs = model_server_blocks(recovered, "restart");
  EXPECT_GT(ours.size(), 100u);
  EXPECT_EQ(ours.size(), theirs.size());
  EXPECT_EQ(difference(ours, theirs), "");
}

// The model server is down when the capture starts: the capture is accepted anyway, the
// packages wait, and everything arrives once it comes up.
TEST(ModelServerRestart, DownAtTheStartDeliversLater) {
  ASSERT_TRUE(std::filesystem::exists(seven_scenes())) << "no " << seven_scenes() << " (the 7-Scenes test data; set SLAMCAST_DATA_DIR, CI has it)";
  TempDir data;
  ModelServerProcess model_server(data.path(), free_port());
  Reports reports;
  auto config = reconstruction_config(model_server.port(), reports);
  config.welcome_timeout = 300ms;
  reconstruction::ReconstructionServer reconstruction(config);
  reconstruction.start();

  const auto feed = seven_scenes_feed(20, 5);
  capture::PlayResult result;
  std::thread player([&] { result = capture::play(*feed, channel_to(reconstruction.port()), fast_play("late")); });
  std::this_thread::sleep_for(2s);
  model_server.start();
  player.join();
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_TRUE(result.complete);
  EXPECT_EQ(result.complete->frames_fused(), 20u);
  const auto report = reports.wait(result.accepted.session_id());
  ASSERT_TRUE(report);
  model_server.stop();
  model_server::ModelServer recovered(test_config(data.path()));
  EXPECT_EQ(difference(to_map(report->blocks), model_server_blocks(recovered, "late")), "");
}

}  // namespace
}  // namespace slamcast::test
