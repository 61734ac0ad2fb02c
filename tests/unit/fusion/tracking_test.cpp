// Tracking: coarse-to-fine point-to-plane ICP against the raycast model on the
// noisy synthetic room, and the tracking-lost rule.

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace slamcast::fusion
