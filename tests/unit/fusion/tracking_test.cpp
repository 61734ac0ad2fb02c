// Tracking: coarse-to-fine point-to-plane ICP against the raycast model on the
// noisy synthetic room, and the tracking-lost rule.

#include <gtest/gtest.h>

#include <limits>

#include "tracking_util.h"

namespace slamcast::fusion {
namespace {

// The first second of the noisy room (the whole loop is fusion_slow_tests).
TEST(Tracking, KeepsTheTrajectoryOnTheNoisySyntheticRoom) {
  test::track_synthetic(test::small_scale() ? 10 : 30);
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

// A wall seen straight on does not constrain sliding along it or turning about
// its normal: the Gauss-Newton system is singular and the frame is lost at the
// first step (common/icp_loop.h), the pose kept.
TEST(Tracking, LosesTrackOfAPlainWall) {
  for (const float slope : {0.0f, 0.5f}) {
    FusionPipeline pipeline(test::cpu_options(0.02f));
    const dataset::Frame wall = test::wall_frame(2.0f, test::qvga(), 1.0, slope);
    ASSERT_TRUE(pipeline.process(wall, Pose::identity()).integrated);
    const FrameResult r = pipeline.process(wall);
    EXPECT_EQ(r.tracking, TrackingState::kLost) << slope;
    EXPECT_EQ(r.icp.iterations, 1) << slope;
    EXPECT_FALSE(r.integrated) << slope;
    EXPECT_EQ(r.pose.translation, Pose::identity().translation) << slope;
  }
}

// ICP does not start (no step, nothing integrated) with too little model in
// view (a reference raycast under 2 % of the image) or no valid depth.
TEST(Tracking, DoesNotStartWithoutModelOrDepth) {
  {
    FusionPipeline pipeline(test::cpu_options(0.02f));
    ASSERT_TRUE(pipeline.process(test::wall_frame(2.0f, test::qvga(), 0.01), Pose::identity()).integrated);
    const FrameResult r = pipeline.process(test::wall_frame(2.0f));
    EXPECT_EQ(r.tracking, TrackingState::kLost);
    EXPECT_EQ(r.icp.iterations, 0);
    EXPECT_FALSE(r.integrated);
  }
  const dataset::SyntheticSequence seq(test::synthetic_options(2, test::qvga()));
  FusionPipeline pipeline(test::cpu_options(0.02f));
  dataset::Frame f = seq.render(0);
  ASSERT_TRUE(pipeline.process(f, f.ground_truth).integrated);
  // Beyond max_depth (5 m), below min_depth and NaN: nothing is valid.
  for (const float depth : {9.0f, 0.05f, std::numeric_limits<float>::quiet_NaN()}) {
    dataset::Frame far = seq.render(1);
    for (float& d : far.depth.pixels()) d = depth;
    const FrameResult r = pipeline.process(far);
    EXPECT_EQ(r.tracking, TrackingState::kLost) << depth;
    EXPECT_EQ(r.icp.iterations, 0) << depth;
    EXPECT_FALSE(r.integrated) << depth;
  }
  f = seq.render(1);
  EXPECT_EQ(pipeline.process(f).tracking, TrackingState::kTracked);
}

}  // namespace
}  // namespace slamcast::fusion
