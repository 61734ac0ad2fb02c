// Capture sessions on the CUDA backend (run on the device): the model server ends with the
// reconstruction's model, several sessions share the GPU, and a CUDA session fuses exactly
// what a CPU session fuses (libs/fusion keeps the CPU backend an exact oracle). Synthetic
// frames, so that the device needs no data folder.

#include <gtest/gtest.h>

#include <thread>

#include "fixture.h"
#include "slamcast/core/device.h"

namespace slamcast::test {
namespace {

class GpuReconstruction : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!cuda_available()) GTEST_SKIP() << "no CUDA device";
    model_server_ = std::make_unique<model_server::ModelServer>(test_config());
    model_server_->start();
    dataset::SyntheticOptions synthetic;
    synthetic.frames = small() ? 20 : 90;
    synthetic.render.min_depth = 0.2f;
    synthetic.render.max_depth = 5.0f;
    feed_ = capture::synthetic_feed(synthetic);
    for (size_t i = 0; i < feed_->size(); ++i) frames_.push_back(feed_->frame(i, true));
  }

  static bool small() {
    const char* scale = std::getenv("SLAMCAST_TEST_SCALE");
    return scale && std::string(scale) == "small";
  }

  std::unique_ptr<reconstruction::ReconstructionServer> start(const std::string& device,
                                                              const std::string& cuda_wait = "auto") {
    reconstruction::ReconstructionConfig config = reconstruction_config(model_server_->port(), reports_, device);
    config.cuda_wait = cuda_wait;
    auto server = std::make_unique<reconstruction::ReconstructionServer>(config);
    server->start();
    return server;
  }

  Reports reports_;
  std::unique_ptr<model_server::ModelServer> model_server_;
  std::unique_ptr<capture::FrameFeed> feed_;
  std::vector<v1::RgbdFrame> frames_;
};

TEST_F(GpuReconstruction, CudaSessionEndsEqualAtTheModelServer) {
  auto server = start("cuda");
  const auto result = capture::play_frames(feed_->hello(), frames_, channel_to(server->port()), fast_play("gpu"));
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  EXPECT_EQ(result.accepted.backend(), "cuda:0");
  EXPECT_EQ(result.complete->frames_fused(), frames_.size());
  const auto report = reports_.wait(result.accepted.session_id());
  ASSERT_TRUE(report && report->complete);
  const TsdfMap ours = to_map(report->blocks);
  EXPECT_GT(ours.size(), 100u);
  EXPECT_EQ(difference(ours, model_server_blocks(*model_server_, "gpu")), "");
}

TEST_F(GpuReconstruction, CudaFusesExactlyWhatTheCpuFuses) {
  auto gpu = start("cuda");
  auto cpu = start("cpu");
  const auto a = capture::play_frames(feed_->hello(), frames_, channel_to(gpu->port()), fast_play("oracle-gpu"));
  const auto b = capture::play_frames(feed_->hello(), frames_, channel_to(cpu->port()), fast_play("oracle-cpu"));
  ASSERT_TRUE(a.status.ok() && b.status.ok()) << a.status.error_message() << b.status.error_message();
  const auto ra = reports_.wait(a.accepted.session_id());
  const auto rb = reports_.wait(b.accepted.session_id());
  ASSERT_TRUE(ra && rb);
  EXPECT_EQ(difference(to_map(rb->blocks), to_map(ra->blocks)), "");
}

// With the fusion threads sleeping while they wait (--cuda-wait block, the mode for many sessions).
TEST_F(GpuReconstruction, ConcurrentSessionsShareTheGpu) {
  auto server = start("cuda", "block");
  EXPECT_EQ(cuda_wait(), CudaWait::kBlock);
  const int sessions = small() ? 2 : 8;
  std::vector<capture::PlayResult> results(sessions);
  std::vector<std::thread> players;
  for (int i = 0; i < sessions; ++i) {
    players.emplace_back([&, i] {
      auto options = fast_play("shared-" + std::to_string(i));
      options.rate = 30;
      results[i] = capture::play_frames(feed_->hello(), frames_, channel_to(server->port()), options);
    });
  }
  for (auto& t : players) t.join();
  for (int i = 0; i < sessions; ++i) {
    ASSERT_TRUE(results[i].status.ok()) << results[i].status.error_message();
    EXPECT_EQ(results[i].accepted.backend().rfind("cuda:", 0), 0u) << results[i].accepted.backend();
    EXPECT_EQ(results[i].complete->frames_dropped(), 0u) << "30 Hz per session must keep up on the GPU";
    const auto report = reports_.wait(results[i].accepted.session_id());
    ASSERT_TRUE(report && report->complete);
    EXPECT_EQ(difference(to_map(report->blocks), model_server_blocks(*model_server_, "shared-" + std::to_string(i))),
              "");
  }
}

}  // namespace
}  // namespace slamcast::test
