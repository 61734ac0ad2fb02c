// The pipeline on hand-made and synthetic frames: TSDF values, weight cap,
// colour, errors, pool exhaustion and eviction, scene reset, raycasting.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

#include "common/volume.h"
#include "fusion_test_util.h"
#include "slamcast/core/device.h"

namespace slamcast::fusion {
namespace {

using test::expect_error;

// A fronto-parallel wall at `depth` metres seen from the identity pose.
dataset::Frame wall_frame(float depth, Rgb8 color, Intrinsics k = test::qvga()) {
  dataset::Frame f;
  f.intrinsics = k;
  f.depth.resize(k.width, k.height, depth);
  f.color.resize(k.width, k.height, color);
  f.ground_truth = Pose::identity();
  return f;
}

Vec3f voxel_center(BlockKey key, int i, float voxel) {
  const int x = i % kBlockSide, y = (i / kBlockSide) % kBlockSide, z = i / (kBlockSide * kBlockSide);
  return Vec3f{static_cast<float>(key.x() * kBlockSide + x), static_cast<float>(key.y() * kBlockSide + y),
               static_cast<float>(key.z() * kBlockSide + z)} *
         voxel;
}

TEST(Integration, TsdfOfAWallIsTheProjectiveDistance) {
  const float voxel = 0.01f;
  FusionOptions o = test::cpu_options(voxel);
  FusionPipeline pipeline(o);
  const dataset::Frame f = wall_frame(1.0f, Rgb8{10, 200, 30});
  ASSERT_TRUE(pipeline.process(f, Pose::identity()).integrated);
  size_t observed = 0, in_band = 0;
  for (const BlockRecord& b : pipeline.blocks()) {
    for (int i = 0; i < kBlockVoxels; ++i) {
      const TsdfVoxel& v = b.block.voxels[i];
      const Vec3f p = voxel_center(b.key, i, voxel);
      const float u = f.intrinsics.fx * p.x / p.z + f.intrinsics.cx, w = f.intrinsics.fy * p.y / p.z + f.intrinsics.cy;
      const bool sees = p.z > 0 && u > -0.49f && w > -0.49f && u < f.intrinsics.width - 0.51f &&
                        w < f.intrinsics.height - 0.51f;
      const float sdf = 1.0f - p.z;
      if (!sees || sdf < -o.truncation + 1e-5f) {
        if (!sees || sdf < -o.truncation - 1e-5f) {
          EXPECT_FALSE(v.observed()) << p.x << " " << p.y << " " << p.z;
        }
        continue;
      }
      if (std::abs(sdf + o.truncation) < 1e-5f) continue;  // on the edge of the band: either way
      ASSERT_TRUE(v.observed()) << p.x << " " << p.y << " " << p.z;
      ++observed;
      EXPECT_NEAR(v.tsdf, std::min(1.0f, sdf / o.truncation), 1e-5f);
      EXPECT_EQ(v.weight, 1.0f);
      if (sdf < o.truncation - 1e-5f) {
        ++in_band;
        EXPECT_EQ(Rgb8(v.r, v.g, v.b), (Rgb8{10, 200, 30}));
      }
    }
  }
  EXPECT_GT(observed, 10000u);
  EXPECT_GT(in_band, 5000u);
}

TEST(Integration, WeightsStopAtTheCapAndTheAverageHolds) {
  FusionOptions o = test::cpu_options(0.01f);
  o.max_weight = 20.0f;
  FusionPipeline pipeline(o);
  const dataset::Frame near = wall_frame(1.0f, Rgb8{0, 0, 0});
  const dataset::Frame far = wall_frame(1.02f, Rgb8{200, 100, 50});
  for (int i = 0; i < 25; ++i) pipeline.process(near, Pose::identity());
  for (int i = 0; i < 25; ++i) pipeline.process(far, Pose::identity());
  // After the cap a running average with weight 20: the wall moved 2 cm and
  // 25 updates of (1 - 1/21) bring the TSDF within 30% of the new distance.
  const std::vector<BlockRecord> blocks = pipeline.blocks();
  size_t checked = 0;
  for (const BlockRecord& b : blocks) {
    for (int i = 0; i < kBlockVoxels; ++i) {
      const TsdfVoxel& v = b.block.voxels[i];
      if (!v.observed()) continue;
      EXPECT_LE(v.weight, 20.0f);
      const Vec3f p = voxel_center(b.key, i, 0.01f);
      if (std::abs(p.x) > 0.3f || std::abs(p.y) > 0.3f || p.z < 0.97f || p.z > 1.05f) continue;
      ++checked;
      EXPECT_EQ(v.weight, 20.0f);
      const float old_t = (1.0f - p.z) / o.truncation, new_t = (1.02f - p.z) / o.truncation;
      const float keep = std::pow(20.0f / 21.0f, 25.0f);
      EXPECT_NEAR(v.tsdf, new_t + (old_t - new_t) * keep, 2e-3f);
      EXPECT_GT(v.r, 100);
    }
  }
  EXPECT_GT(checked, 100u);
}

TEST(Options, AreValidated) {
  auto bad = [](auto change, const char* fragment) {
    FusionOptions o;
    change(o);
    expect_error([&] { FusionPipeline p(o); }, ErrorCode::kInvalidArgument, fragment);
  };
  bad([](FusionOptions& o) { o.voxel_size = 0; }, "voxel_size");
  bad([](FusionOptions& o) { o.voxel_size = NAN; }, "voxel_size");
  bad([](FusionOptions& o) { o.truncation = 0.001f; }, "truncation");
  bad([](FusionOptions& o) { o.max_depth = 0.05f; }, "max_depth");
  bad([](FusionOptions& o) { o.max_weight = 0; }, "max_weight");
  bad([](FusionOptions& o) { o.pool_blocks = 0; }, "pool_blocks");
  bad([](FusionOptions& o) { o.swap_out_frames = 0; }, "swap_out_frames");
  bad([](FusionOptions& o) { o.ema_tau = 0; }, "ema_tau");
  bad([](FusionOptions& o) { o.tracking.min_inlier_ratio = 2; }, "min_inlier_ratio");
  if (!cuda_available()) {
    FusionOptions o;
    o.backend = Backend::kCuda;
    o.pool_blocks = 1024;
    expect_error([&] { FusionPipeline p(o); }, ErrorCode::kUnavailable, "CUDA");
  }
}

TEST(Frames, BadFramesAreRejectedAndChangeNothing) {
  FusionPipeline pipeline(test::cpu_options(0.01f));
  const dataset::Frame good = wall_frame(1.0f, Rgb8{1, 2, 3});
  ASSERT_TRUE(pipeline.process(good, Pose::identity()).integrated);
  const size_t blocks = pipeline.block_count();
  dataset::Frame f = good;
  f.depth.resize(10, 10, 1.0f);
  expect_error([&] { pipeline.process(f, Pose::identity()); }, ErrorCode::kInvalidArgument, "does not match");
  f = good;
  f.depth = {};
  expect_error([&] { pipeline.process(f, Pose::identity()); }, ErrorCode::kInvalidArgument, "no depth");
  f = good;
  f.color.resize(5, 5);
  expect_error([&] { pipeline.process(f, Pose::identity()); }, ErrorCode::kInvalidArgument, "colour");
  f = good;
  f.intrinsics.fx = 0;
  expect_error([&] { pipeline.process(f, Pose::identity()); }, ErrorCode::kInvalidArgument, "intrinsics");
  Pose nan_pose;
  nan_pose.translation.x = NAN;
  expect_error([&] { pipeline.process(good, nan_pose); }, ErrorCode::kInvalidArgument, "pose");
  expect_error([&] { pipeline.raycast(Pose::identity(), Intrinsics{}); }, ErrorCode::kInvalidArgument, "intrinsics");
  EXPECT_EQ(pipeline.block_count(), blocks);
  EXPECT_EQ(pipeline.stats().frames, 1u);
  // Depth outside the range, NaN and negative values are ignored, not fused.
  f = good;
  for (float& d : f.depth.pixels()) d = NAN;
  f.depth(0, 0) = -1.0f;
  f.depth(1, 0) = 100.0f;
  const FrameResult r = pipeline.process(f, Pose::identity());
  EXPECT_EQ(r.visible_blocks, 0u);
  EXPECT_EQ(pipeline.block_count(), blocks);
}

TEST(Pool, ExhaustionIsReportedAndChangesNothing) {
  FusionOptions o = test::cpu_options(0.01f);
  o.pool_blocks = 64;
  FusionPipeline pipeline(o);
  const dataset::SyntheticSequence seq(test::synthetic_options(1, test::qvga()));
  const dataset::Frame frame = seq.render(0);
  const FrameResult r = pipeline.process(frame, frame.ground_truth);
  EXPECT_TRUE(r.pool_exhausted);
  EXPECT_FALSE(r.integrated);
  EXPECT_GT(r.visible_blocks, 64u);
  EXPECT_EQ(pipeline.block_count(), 0u);
  EXPECT_EQ(pipeline.stream_set_size(), 0u);
  EXPECT_EQ(pipeline.stats().exhausted_frames, 1u);
  EXPECT_EQ(pipeline.stats().resident_blocks, 0u);
  // A frame that fits afterwards is integrated.
  const FrameResult small = pipeline.process(wall_frame(1.0f, Rgb8{}, Intrinsics{8, 8, 30.0f, 30.0f, 3.5f, 3.5f}),
                                             Pose::identity());
  EXPECT_FALSE(small.pool_exhausted);
  EXPECT_TRUE(small.integrated);
  EXPECT_EQ(pipeline.block_count(), small.visible_blocks);
}

// With a pool that holds one view but not the scene, blocks are evicted to host
// storage and swapped back in: the model ends exactly as with a large pool.
TEST(Pool, ASmallPoolLosesNothing) {
  dataset::SyntheticOptions so = test::synthetic_options(test::small_scale() ? 30 : 90, test::qvga());
  so.path.speed = 2.0f;  // most of the loop: blocks leave and come back
  const dataset::SyntheticSequence seq(so);
  FusionOptions big = test::cpu_options(0.02f);
  big.swap_out_frames = 1000;
  FusionPipeline reference(big);
  FusionOptions small = big;
  uint32_t most_visible = 0;
  std::vector<dataset::Frame> frames(seq.size());
  for (size_t i = 0; i < seq.size(); ++i) {
    seq.render_into(i, frames[i]);
    most_visible = std::max(most_visible, reference.process(frames[i], frames[i].ground_truth).visible_blocks);
  }
  small.pool_blocks = most_visible + most_visible / 4;
  ASSERT_LT(small.pool_blocks, reference.block_count());
  FusionPipeline pipeline(small);
  for (const dataset::Frame& f : frames) {
    const FrameResult r = pipeline.process(f, f.ground_truth);
    ASSERT_FALSE(r.pool_exhausted);
  }
  const PipelineStats s = pipeline.stats();
  EXPECT_GT(s.swapped_out, 0u);
  EXPECT_GT(s.swapped_in, 0u);
  EXPECT_LE(s.resident_blocks, small.pool_blocks);
  EXPECT_EQ(s.blocks, s.resident_blocks + s.host_blocks);
  const std::vector<BlockRecord> a = reference.blocks(), b = pipeline.blocks();
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].key, b[i].key);
    ASSERT_TRUE(a[i].block == b[i].block) << "block " << a[i].key.x() << " " << a[i].key.y() << " " << a[i].key.z();
  }
}

TEST(Reset, RemovesExactlyTheVisibleBlocks) {
  const dataset::SyntheticSequence seq(test::synthetic_options(40, test::qvga()));
  FusionOptions o = test::cpu_options(0.02f);
  o.swap_out_frames = 3;
  o.prefetch_threshold = 1e9;  // queue the visible blocks every 5 s
  o.prefetch_interval = 0.5;
  FusionPipeline pipeline(o);
  for (size_t i = 0; i < seq.size(); i += 2) {
    const dataset::Frame f = seq.render(i);
    pipeline.process(f, f.ground_truth);
  }
  const std::vector<BlockKey> visible = pipeline.visible_blocks();
  ASSERT_FALSE(visible.empty());
  const std::vector<BlockRecord> before = pipeline.blocks();
  const std::vector<BlockKey> removed = pipeline.reset_visible();
  EXPECT_EQ(removed, visible);
  const std::set<BlockKey> gone(removed.begin(), removed.end());
  std::vector<BlockRecord> expected;
  for (const BlockRecord& b : before) {
    if (!gone.count(b.key)) expected.push_back(b);
  }
  const std::vector<BlockRecord> after = pipeline.blocks();
  ASSERT_EQ(after.size(), expected.size());
  for (size_t i = 0; i < after.size(); ++i) {
    EXPECT_EQ(after[i].key, expected[i].key);
    EXPECT_TRUE(after[i].block == expected[i].block);
  }
  EXPECT_EQ(pipeline.block_count(), before.size() - removed.size());
  EXPECT_TRUE(pipeline.visible_blocks().empty());
  // None of them is still waiting to be streamed.
  for (const BlockKey& k : pipeline.extract_package(1u << 20).keys) EXPECT_FALSE(gone.count(k));
  // The next frame without a pose starts over at the last pose.
  const dataset::Frame f = seq.render(seq.size() - 1);
  const FrameResult r = pipeline.process(f);
  EXPECT_EQ(r.tracking, TrackingState::kInitial);
  EXPECT_TRUE(r.integrated);
  EXPECT_GT(r.new_blocks, 0u);
}

// A region reset deletes the visible blocks the predicate picks and nothing else; picking none
// changes nothing, tracking included.
TEST(Reset, RegionRemovesOnlyTheSelectedVisibleBlocks) {
  const dataset::SyntheticSequence seq(test::synthetic_options(40, test::qvga()));
  FusionOptions o = test::cpu_options(0.02f);
  o.swap_out_frames = 3;
  FusionPipeline pipeline(o);
  for (size_t i = 0; i < seq.size(); i += 2) {
    const dataset::Frame f = seq.render(i);
    pipeline.process(f, f.ground_truth);
  }
  const std::vector<BlockKey> visible = pipeline.visible_blocks();
  ASSERT_GT(visible.size(), 10u);
  const std::vector<BlockRecord> before = pipeline.blocks();

  EXPECT_TRUE(pipeline.reset_visible([](BlockKey) { return false; }).empty());
  EXPECT_EQ(pipeline.visible_blocks(), visible);
  EXPECT_EQ(pipeline.block_count(), before.size());

  // Half of the visible blocks by x; invisible blocks on that side stay.
  std::vector<int> xs;
  for (const BlockKey& k : visible) xs.push_back(k.x());
  std::nth_element(xs.begin(), xs.begin() + xs.size() / 2, xs.end());
  const int split = xs[xs.size() / 2];
  const auto low_x = [split](BlockKey k) { return k.x() < split; };
  std::vector<BlockKey> expected_removed;
  for (const BlockKey& k : visible) {
    if (low_x(k)) expected_removed.push_back(k);
  }
  ASSERT_FALSE(expected_removed.empty());
  ASSERT_LT(expected_removed.size(), visible.size());
  size_t invisible_low = 0;
  const std::set<BlockKey> in_view(visible.begin(), visible.end());
  for (const BlockRecord& b : before) invisible_low += low_x(b.key) && !in_view.count(b.key) ? 1 : 0;

  const std::vector<BlockKey> removed = pipeline.reset_visible(low_x);
  EXPECT_EQ(removed, expected_removed);
  const std::set<BlockKey> gone(removed.begin(), removed.end());
  const std::vector<BlockRecord> after = pipeline.blocks();
  ASSERT_EQ(after.size(), before.size() - removed.size());
  size_t a = 0, kept_low = 0;
  for (const BlockRecord& b : before) {
    if (gone.count(b.key)) continue;
    ASSERT_EQ(after[a].key, b.key);
    EXPECT_TRUE(after[a].block == b.block);
    kept_low += low_x(b.key) ? 1 : 0;
    ++a;
  }
  EXPECT_EQ(kept_low, invisible_low);
  for (const BlockKey& k : pipeline.extract_package(1u << 20).keys) EXPECT_FALSE(gone.count(k));
  std::vector<BlockKey> survivors;
  for (const BlockKey& k : visible) {
    if (!low_x(k)) survivors.push_back(k);
  }
  EXPECT_EQ(pipeline.visible_blocks(), survivors);
  // The same frame again, without its pose: tracked against the blocks that stayed, and
  // the deleted blocks are built again (give or take the band's edges at the tracked pose).
  const dataset::Frame f = seq.render(seq.size() - 2);
  const FrameResult r = pipeline.process(f);
  EXPECT_EQ(r.tracking, TrackingState::kTracked);
  EXPECT_TRUE(r.integrated);
  EXPECT_NEAR(static_cast<double>(r.new_blocks), static_cast<double>(removed.size()), 0.05 * removed.size() + 2);
}

TEST(Raycast, SeesTheFusedSurfaceWhereTheCameraSawIt) {
  const float voxel = 0.01f;
  const dataset::SyntheticSequence seq(test::synthetic_options(40, test::qvga()));
  FusionPipeline pipeline(test::cpu_options(voxel));
  for (size_t i = 0; i < seq.size(); i += 2) {
    const dataset::Frame f = seq.render(i);
    pipeline.process(f, f.ground_truth);
  }
  const size_t view = 21;
  dataset::Frame truth;
  dataset::RenderedSurface surface;
  seq.renderer().render(seq.pose(view), view, truth, nullptr, &surface);
  const RaycastImage image = pipeline.raycast(seq.pose(view), seq.intrinsics());
  ASSERT_EQ(image.depth.width(), truth.depth.width());
  size_t both = 0, truth_valid = 0;
  std::vector<double> errors, angles;
  double color = 0;
  const Mat3f world_to_camera = seq.pose(view).rotation.transposed();
  for (int y = 2; y < truth.depth.height() - 2; ++y) {
    for (int x = 2; x < truth.depth.width() - 2; ++x) {
      if (!(truth.depth(x, y) > 0)) continue;
      ++truth_valid;
      if (!(image.depth(x, y) > 0)) continue;
      ++both;
      errors.push_back(std::abs(image.depth(x, y) - truth.depth(x, y)));
      const Vec3f n = image.normal(x, y), t = world_to_camera * surface.normal(x, y);
      if (dot(n, n) > 0) angles.push_back(std::acos(std::clamp(static_cast<double>(dot(n, t)), -1.0, 1.0)) * 180 / M_PI);
      const Rgb8 a = image.color(x, y), b = truth.color(x, y);
      color += (std::abs(a.r - b.r) + std::abs(a.g - b.g) + std::abs(a.b - b.b)) / 3.0;
    }
  }
  ASSERT_GT(truth_valid, 0u);
  EXPECT_GT(static_cast<double>(both) / truth_valid, 0.95);
  std::sort(errors.begin(), errors.end());
  EXPECT_LT(errors[errors.size() / 2], 0.25 * voxel);
  EXPECT_LT(errors[errors.size() * 95 / 100], 1.0 * voxel);
  // Normals from neighbouring raycast points (1 cm apart here, each within a
  // millimetre or so): a few degrees off, more across edges.
  std::sort(angles.begin(), angles.end());
  ASSERT_GT(angles.size(), both * 9 / 10);
  EXPECT_LT(angles[angles.size() / 2], 6.0);
  EXPECT_LT(angles[angles.size() * 8 / 10], 12.0);
  EXPECT_LT(color / both, 12.0);
}

}  // namespace
}  // namespace slamcast::fusion
