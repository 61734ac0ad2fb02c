// Tracking: coarse-to-fine point-to-plane ICP against the raycast model, on the
// noisy synthetic room and on the 300 frames of 7scenes-300, started from the
// first pose.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "fusion_test_util.h"
#include "slamcast/dataset/trajectory.h"
#if SLAMCAST_TEST_READERS
#include "slamcast/dataset/dataset.h"
#endif

namespace slamcast::fusion {
namespace {

struct TrackRun {
  std::vector<Pose> estimate, reference;
  size_t lost = 0, tracked = 0;
  double max_error = 0;
};

template <class FrameAt>
TrackRun track(FusionPipeline& pipeline, size_t frames, FrameAt&& frame_at) {
  TrackRun run;
  dataset::Frame frame;
  for (size_t i = 0; i < frames; ++i) {
    frame_at(i, frame);
    const FrameResult r = pipeline.process(frame, i == 0 ? frame.ground_truth : std::nullopt);
    run.lost += r.tracking == TrackingState::kLost;
    run.tracked += r.tracking == TrackingState::kTracked;
    run.estimate.push_back(r.pose);
    run.reference.push_back(*frame.ground_truth);
    run.max_error = std::max(run.max_error, static_cast<double>(norm(r.pose.translation - frame.ground_truth->translation)));
  }
  return run;
}

TEST(Tracking, KeepsTheTrajectoryOnTheNoisySyntheticRoom) {
  const size_t frames = test::small_scale() ? 15 : 120;
  const dataset::SyntheticSequence seq(test::synthetic_options(frames, test::vga(), /*noise=*/true));
  FusionOptions o = test::cpu_options(0.01f);
  FusionPipeline pipeline(o);
  const TrackRun run = track(pipeline, seq.size(), [&](size_t i, dataset::Frame& f) { seq.render_into(i, f); });
  const auto ate = dataset::absolute_trajectory_error(run.estimate, run.reference, dataset::TrajectoryAlignment::kNone);
  std::printf("synthetic: ATE %.4f m, max %.4f m, %zu tracked, %zu lost\n", ate.rmse, run.max_error, run.tracked,
              run.lost);
  EXPECT_EQ(run.lost, 0u);
  EXPECT_EQ(run.tracked, frames - 1);
  EXPECT_LE(ate.rmse, 0.01);
}

TEST(Tracking, LosesTrackOfAJumpAndKeepsThePose) {
  const dataset::SyntheticSequence seq(test::synthetic_options(40, test::qvga()));
  FusionPipeline pipeline(test::cpu_options(0.02f));
  dataset::Frame f = seq.render(0);
  ASSERT_TRUE(pipeline.process(f, f.ground_truth).integrated);
  // The camera seen 1.3 s later, far beyond the largest allowed jump.
  f = seq.render(39);
  const size_t blocks = pipeline.block_count();
  const FrameResult r = pipeline.process(f);
  EXPECT_EQ(r.tracking, TrackingState::kLost);
  EXPECT_FALSE(r.integrated);
  EXPECT_EQ(pipeline.block_count(), blocks);
  EXPECT_EQ(r.pose.translation, seq.pose(0).translation);
  EXPECT_EQ(pipeline.stats().lost_frames, 1u);
  // Back near the last good pose it tracks again.
  f = seq.render(1);
  EXPECT_EQ(pipeline.process(f).tracking, TrackingState::kTracked);
}

#if SLAMCAST_TEST_READERS
// 7scenes-300 (CI has it; a missing folder is a failure, not a skip). At 10 mm
// all 300 frames (label unit); the 5 mm run is fusion_slow_tests.
void track_seven_scenes(float voxel, size_t frames) {
  const std::filesystem::path root = test::data_dir() / "7scenes-300";
  ASSERT_TRUE(std::filesystem::exists(root)) << root << " is missing (set SLAMCAST_DATA_DIR)";
  dataset::DatasetOptions d;
  d.count = frames;
  const dataset::Dataset data = dataset::open_dataset(root, d);
  ASSERT_EQ(data.size(), frames);
  FusionOptions o = test::cpu_options(voxel);
  o.max_depth = 4.0f;
  FusionPipeline pipeline(o);
  const TrackRun run = track(pipeline, data.size(), [&](size_t i, dataset::Frame& f) { data.read_into(i, f); });
  const auto ate = dataset::absolute_trajectory_error(run.estimate, run.reference, dataset::TrajectoryAlignment::kNone);
  std::printf("7scenes-300 at %.0f mm: ATE %.4f m, max %.4f m, %zu tracked, %zu lost\n", voxel * 1000, ate.rmse,
              run.max_error, run.tracked, run.lost);
  EXPECT_EQ(run.lost, 0u);
  EXPECT_LE(run.max_error, 0.03);
}

TEST(Tracking, StaysWithinThreeCentimetresOnSevenScenes) {
  track_seven_scenes(0.01f, test::small_scale() ? 30 : 300);
}
#endif

}  // namespace
}  // namespace slamcast::fusion
