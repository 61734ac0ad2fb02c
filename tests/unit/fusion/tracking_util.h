#pragma once
// Tracking runs shared by fusion_tests and fusion_slow_tests: a sequence tracked
// from its first ground-truth pose, compared with the ground truth.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>

#include "fusion_test_util.h"
#include "slamcast/dataset/trajectory.h"
#if SLAMCAST_TEST_READERS
#include "slamcast/dataset/dataset.h"
#endif

namespace slamcast::fusion::test {

struct TrackRun {
  std::vector<Pose> estimate, reference;
  size_t lost = 0, tracked = 0;
  double max_error = 0;
};

template <class FrameAt>
inline TrackRun track(FusionPipeline& pipeline, size_t frames, FrameAt&& frame_at) {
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

// The noisy synthetic room at 10 mm: no frame lost, ATE <= 1 cm.
inline void track_synthetic(size_t frames) {
  const dataset::SyntheticSequence seq(synthetic_options(frames, vga(), /*noise=*/true));
  FusionPipeline pipeline(cpu_options(0.01f));
  const TrackRun run = track(pipeline, seq.size(), [&](size_t i, dataset::Frame& f) { seq.render_into(i, f); });
  const auto ate = dataset::absolute_trajectory_error(run.estimate, run.reference, dataset::TrajectoryAlignment::kNone);
  std::printf("synthetic, %zu frames: ATE %.4f m, max %.4f m, %zu tracked, %zu lost\n", frames, ate.rmse,
              run.max_error, run.tracked, run.lost);
  EXPECT_EQ(run.lost, 0u);
  EXPECT_EQ(run.tracked, frames - 1);
  EXPECT_LE(ate.rmse, 0.01);
}

#if SLAMCAST_TEST_READERS
// 7scenes-300 (CI has it; a missing folder is a failure, not a skip), tracked
// from the first provided pose: no frame lost, and the trajectory within 3 cm
// (RMSE) of the provided poses after rigid alignment. Unaligned, the error peaks
// at ~9 cm mid-sequence: the provided poses are not an ICP optimum of this depth
// with the published intrinsics (fused with the provided poses for 100 frames,
// one ICP step at frame 100 moves 3 cm away from the provided pose).
inline void track_seven_scenes(float voxel, size_t frames) {
  const std::filesystem::path root = data_dir() / "7scenes-300";
  ASSERT_TRUE(std::filesystem::exists(root)) << root << " is missing (set SLAMCAST_DATA_DIR)";
  dataset::DatasetOptions d;
  d.count = frames;
  const dataset::Dataset data = dataset::open_dataset(root, d);
  ASSERT_EQ(data.size(), frames);
  FusionOptions o = cpu_options(voxel);
  o.max_depth = 4.0f;
  FusionPipeline pipeline(o);
  const TrackRun run = track(pipeline, data.size(), [&](size_t i, dataset::Frame& f) { data.read_into(i, f); });
  const auto ate = dataset::absolute_trajectory_error(run.estimate, run.reference, dataset::TrajectoryAlignment::kNone);
  const auto aligned =
      dataset::absolute_trajectory_error(run.estimate, run.reference, dataset::TrajectoryAlignment::kRigid);
  std::printf("7scenes-300 at %.0f mm, %zu frames: ATE %.4f m (rigidly aligned %.4f m), max %.4f m, %zu tracked, %zu lost\n",
              voxel * 1000, frames, ate.rmse, aligned.rmse, run.max_error, run.tracked, run.lost);
  EXPECT_EQ(run.lost, 0u);
  EXPECT_LE(aligned.rmse, 0.03);
}
#endif

}  // namespace slamcast::fusion::test
