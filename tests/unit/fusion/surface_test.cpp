// Reconstruction accuracy with given poses on the analytic synthetic room.

#include <gtest/gtest.h>

#include "fusion_test_util.h"

namespace slamcast::fusion {
namespace {

using test::small_scale;

class SurfaceAccuracy : public ::testing::TestWithParam<float> {};

TEST_P(SurfaceAccuracy, SurfaceLiesWithinHalfAVoxelOfTheTruth) {
  const float voxel = GetParam();
  const size_t frames = small_scale() ? 6 : 15;
  const dataset::SyntheticSequence seq(test::synthetic_options(frames * 3, small_scale() ? test::qvga() : test::vga()));
  FusionPipeline pipeline(test::cpu_options(voxel));
  dataset::Frame frame;
  double ms = 0;
  for (size_t i = 0; i < seq.size(); i += 3) {
    seq.render_into(i, frame);
    const FrameResult r = pipeline.process(frame, frame.ground_truth);
    ASSERT_TRUE(r.integrated);
    EXPECT_EQ(r.tracking, TrackingState::kGiven);
    ms += r.timings.allocation_ms + r.timings.integration_ms;
  }
  const test::SurfaceError e = test::surface_error(pipeline.blocks(), voxel, seq.scene());
  RecordProperty("mean_error_voxels", std::to_string(e.mean / voxel));
  std::printf("voxel %.3f: %zu blocks, %zu surface points, mean error %.3f voxels, max %.3f voxels, %.2f ms/frame\n",
              voxel, pipeline.block_count(), e.points, e.mean / voxel, e.max / voxel, ms / frames);
  ASSERT_GT(e.points, 1000u);
  EXPECT_LE(e.mean, 0.5 * voxel);
}

INSTANTIATE_TEST_SUITE_P(VoxelSizes, SurfaceAccuracy, ::testing::Values(0.01f, 0.005f));

}  // namespace
}  // namespace slamcast::fusion
