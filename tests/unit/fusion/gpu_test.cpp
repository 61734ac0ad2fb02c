// The CUDA backend against the CPU oracle: the same frames through both give
// the same block set, voxels equal within float tolerance, the same raycasts,
// the same extracted packages after finish(), and tracking that agrees.
// SLAMCAST_TEST_SCALE=small (compute-sanitizer) runs fewer, smaller frames.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <random>

#include "fusion_test_util.h"
#include "slamcast/core/device.h"
#include "slamcast/dataset/trajectory.h"
#include "stream_receiver.h"

namespace slamcast::fusion {
namespace {

using test::small_scale;

FusionOptions options_for(Backend backend, float voxel) {
  FusionOptions o = test::cpu_options(voxel);
  o.backend = backend;
  // One 5 mm frame needs more than 2^15 blocks: a smaller pool refuses it.
  o.pool_blocks = 1u << 17;
  return o;
}

Intrinsics test_camera() { return small_scale() ? test::qvga() : test::vga(); }

struct VoxelDifference {
  size_t blocks = 0;
  size_t key_mismatches = 0;
  size_t voxels = 0;
  float max_tsdf = 0;
  float max_weight = 0;
  int max_color = 0;
};

VoxelDifference compare_models(const std::vector<BlockRecord>& cpu, const std::vector<BlockRecord>& gpu) {
  VoxelDifference d;
  d.blocks = cpu.size();
  std::map<BlockKey, const TsdfBlock*> by_key;
  for (const BlockRecord& r : gpu) by_key[r.key] = &r.block;
  d.key_mismatches = cpu.size() > gpu.size() ? cpu.size() - gpu.size() : gpu.size() - cpu.size();
  for (const BlockRecord& r : cpu) {
    const auto it = by_key.find(r.key);
    if (it == by_key.end()) {
      ++d.key_mismatches;
      continue;
    }
    for (int v = 0; v < kBlockVoxels; ++v) {
      const TsdfVoxel& a = r.block.voxels[v];
      const TsdfVoxel& b = it->second->voxels[v];
      d.max_tsdf = std::max(d.max_tsdf, std::abs(a.tsdf - b.tsdf));
      d.max_weight = std::max(d.max_weight, std::abs(a.weight - b.weight));
      d.max_color = std::max({d.max_color, std::abs(a.r - b.r), std::abs(a.g - b.g), std::abs(a.b - b.b)});
      ++d.voxels;
    }
  }
  return d;
}

void expect_same_model(const FusionPipeline& cpu, const FusionPipeline& gpu) {
  const VoxelDifference d = compare_models(cpu.blocks(), gpu.blocks());
  std::printf("%zu blocks: %zu key mismatches, max |tsdf| %.3g, max |weight| %.3g, max colour %d\n", d.blocks,
              d.key_mismatches, d.max_tsdf, d.max_weight, d.max_color);
  EXPECT_GT(d.blocks, 0u);
  EXPECT_EQ(d.key_mismatches, 0u);
  EXPECT_LE(d.max_tsdf, 1e-5f);
  EXPECT_EQ(d.max_weight, 0.0f);
  EXPECT_LE(d.max_color, 1);
}

class GpuOracle : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(cuda_available()) << "fusion_gpu_tests needs a CUDA device";
  }
};

TEST_F(GpuOracle, SameBlocksAndVoxelsWithGivenPoses) {
  for (float voxel : {0.01f, 0.005f}) {
    const size_t frames = small_scale() ? 3 : 12;
    const dataset::SyntheticSequence seq(test::synthetic_options(frames * 4, test_camera()));
    FusionPipeline cpu(options_for(Backend::kCpu, voxel)), gpu(options_for(Backend::kCuda, voxel));
    dataset::Frame f;
    for (size_t i = 0; i < seq.size(); i += 4) {
      seq.render_into(i, f);
      const FrameResult a = cpu.process(f, f.ground_truth);
      const FrameResult b = gpu.process(f, f.ground_truth);
      ASSERT_TRUE(a.integrated);
      ASSERT_TRUE(b.integrated);
      EXPECT_EQ(a.visible_blocks, b.visible_blocks) << "frame " << i;
      EXPECT_EQ(a.new_blocks, b.new_blocks) << "frame " << i;
      EXPECT_EQ(cpu.block_count(), gpu.block_count()) << "frame " << i;
      EXPECT_EQ(cpu.visible_blocks(), gpu.visible_blocks()) << "frame " << i;
    }
    std::printf("voxel %.3f: ", voxel);
    expect_same_model(cpu, gpu);
  }
}

TEST_F(GpuOracle, SameRaycast) {
  const dataset::SyntheticSequence seq(test::synthetic_options(12, test_camera()));
  FusionPipeline cpu(options_for(Backend::kCpu, 0.01f)), gpu(options_for(Backend::kCuda, 0.01f));
  dataset::Frame f;
  for (size_t i = 0; i < seq.size(); i += 3) {
    seq.render_into(i, f);
    cpu.process(f, f.ground_truth);
    gpu.process(f, f.ground_truth);
  }
  const Pose view = seq.pose(seq.size() - 2);
  const RaycastImage a = cpu.raycast(view, f.intrinsics), b = gpu.raycast(view, f.intrinsics);
  size_t hits = 0, differ = 0, hit_mismatch = 0;
  for (int y = 0; y < f.intrinsics.height; ++y) {
    for (int x = 0; x < f.intrinsics.width; ++x) {
      const float da = a.depth(x, y), db = b.depth(x, y);
      if ((da > 0) != (db > 0)) {
        ++hit_mismatch;
        continue;
      }
      if (!(da > 0)) continue;
      ++hits;
      if (std::abs(da - db) > 1e-4f || norm(a.normal(x, y) - b.normal(x, y)) > 1e-3f) ++differ;
    }
  }
  std::printf("raycast: %zu hits, %zu hit mismatches, %zu differing pixels\n", hits, hit_mismatch, differ);
  EXPECT_GT(hits, static_cast<size_t>(f.intrinsics.width) * f.intrinsics.height / 2);
  EXPECT_LE(hit_mismatch, hits / 1000);
  EXPECT_LE(differ, hits / 1000);
}

// Swap-out, swap-in, prefetch and finish(): the packages a receiver gets from
// each backend build the same model, each change once.
TEST_F(GpuOracle, SameExtractedPackagesAfterFinish) {
  dataset::SyntheticOptions so = test::synthetic_options(small_scale() ? 30 : 150, test::qvga());
  so.path.speed = 2.0f;  // blocks leave the view and come back
  const dataset::SyntheticSequence seq(so);
  auto run = [&](Backend backend, test::StreamReceiver& receiver) {
    FusionOptions o = options_for(backend, 0.02f);
    o.swap_out_frames = 4;
    o.prefetch_threshold = 200;
    o.prefetch_interval = 1.0;
    FusionPipeline pipeline(o);
    dataset::Frame f;
    for (size_t i = 0; i < seq.size(); ++i) {
      seq.render_into(i, f);
      EXPECT_TRUE(pipeline.process(f, f.ground_truth).integrated);
      if (i % 3 == 0) receiver.receive(pipeline.extract_package(100 + 7 * (i % 11)));
    }
    const PipelineStats s = pipeline.stats();
    EXPECT_GT(s.swapped_out, 0u);
    EXPECT_GT(s.swapped_in, 0u);
    pipeline.finish();
    while (pipeline.stream_set_size() > 0) receiver.receive(pipeline.extract_package(97));
    EXPECT_EQ(receiver.repeats(), 0u) << "a block was sent again without a change";
    receiver.expect_model(pipeline.blocks());
    EXPECT_EQ(pipeline.finish(), 0u);
    return pipeline.blocks();
  };
  test::StreamReceiver cpu_receiver, gpu_receiver;
  const std::vector<BlockRecord> cpu = run(Backend::kCpu, cpu_receiver);
  const std::vector<BlockRecord> gpu = run(Backend::kCuda, gpu_receiver);
  const VoxelDifference d = compare_models(cpu, gpu);
  std::printf("packages: cpu %zu blocks in %zu packages, gpu %zu in %zu; %zu key mismatches, max |tsdf| %.3g\n",
              cpu_receiver.received(), cpu_receiver.packages(), gpu_receiver.received(), gpu_receiver.packages(),
              d.key_mismatches, d.max_tsdf);
  EXPECT_EQ(d.key_mismatches, 0u);
  EXPECT_LE(d.max_tsdf, 1e-5f);
  EXPECT_EQ(d.max_weight, 0.0f);
  // Delivery counts may differ: which queued keys a package takes depends on
  // each backend's set order, and a block taken before its next change is sent
  // twice, one taken after once. Each receiver checked above that it got every
  // change once and ends with its pipeline's model.
}

// The whole sequence tracked by each backend on its own model: the poses stay
// together (their differences are rounding: the bilateral filter's expf, the
// sums' order), and no frame is lost on either.
TEST_F(GpuOracle, TrackingAgrees) {
  const size_t frames = small_scale() ? 8 : 40;
  for (const bool noise : {false, true}) {
    const dataset::SyntheticSequence seq(test::synthetic_options(frames, test_camera(), noise));
    FusionPipeline cpu(options_for(Backend::kCpu, 0.01f)), gpu(options_for(Backend::kCuda, 0.01f));
    std::vector<Pose> gpu_poses, truth;
    double max_apart = 0, max_angle = 0;
    dataset::Frame f;
    for (size_t i = 0; i < seq.size(); ++i) {
      seq.render_into(i, f);
      const std::optional<Pose> given = i == 0 ? f.ground_truth : std::nullopt;
      const FrameResult a = cpu.process(f, given);
      const FrameResult b = gpu.process(f, given);
      EXPECT_EQ(a.tracking, b.tracking) << "frame " << i;
      EXPECT_EQ(b.tracking, i == 0 ? TrackingState::kGiven : TrackingState::kTracked) << "frame " << i;
      max_apart = std::max(max_apart, static_cast<double>(norm(a.pose.translation - b.pose.translation)));
      max_angle = std::max(max_angle, dataset::rotation_angle(a.pose.rotation.transposed() * b.pose.rotation));
      gpu_poses.push_back(b.pose);
      truth.push_back(*f.ground_truth);
    }
    const auto ate = dataset::absolute_trajectory_error(gpu_poses, truth, dataset::TrajectoryAlignment::kNone);
    std::printf("tracking%s: cpu and gpu poses at most %.6f m and %.5f deg apart; gpu ATE %.4f m\n",
                noise ? " (noise)" : "", max_apart, max_angle * 180.0 / M_PI, ate.rmse);
    EXPECT_LE(max_apart, noise ? 5e-4 : 1e-4);
    EXPECT_LE(max_angle * 180.0 / M_PI, noise ? 0.05 : 0.01);
    EXPECT_LE(ate.rmse, 0.01);
    // Poses a little apart allocate a few different blocks at the band's edges.
    const double blocks = static_cast<double>(cpu.block_count());
    EXPECT_NEAR(static_cast<double>(gpu.block_count()), blocks, 0.01 * blocks);
  }
}

// One ICP at a time: every other frame is integrated at its true pose on both
// backends, so each tracked frame starts from the same pose on (nearly) the same
// model, and the device loop (reduction, solve, update, convergence) must land
// where the CPU's does.
TEST_F(GpuOracle, IcpAgreesFrameByFrame) {
  const size_t frames = small_scale() ? 8 : 24;
  for (const bool noise : {false, true}) {
    const dataset::SyntheticSequence seq(test::synthetic_options(frames, test_camera(), noise));
    FusionPipeline cpu(options_for(Backend::kCpu, 0.01f)), gpu(options_for(Backend::kCuda, 0.01f));
    double max_apart = 0, max_angle = 0, max_residual = 0, max_inliers = 0;
    int iterations_apart = 0;
    dataset::Frame f;
    for (size_t i = 0; i < seq.size(); ++i) {
      seq.render_into(i, f);
      const std::optional<Pose> given = i % 2 == 0 ? f.ground_truth : std::nullopt;
      const FrameResult a = cpu.process(f, given);
      const FrameResult b = gpu.process(f, given);
      ASSERT_EQ(a.tracking, b.tracking) << "frame " << i;
      if (given) continue;
      EXPECT_EQ(b.tracking, TrackingState::kTracked) << "frame " << i;
      max_apart = std::max(max_apart, static_cast<double>(norm(a.pose.translation - b.pose.translation)));
      max_angle = std::max(max_angle, dataset::rotation_angle(a.pose.rotation.transposed() * b.pose.rotation));
      max_residual = std::max(max_residual, std::abs(static_cast<double>(a.icp.residual - b.icp.residual)) /
                                                std::max(1e-9, static_cast<double>(a.icp.residual)));
      max_inliers = std::max(max_inliers, std::abs(static_cast<double>(a.icp.inliers) - b.icp.inliers) /
                                              std::max(1.0, static_cast<double>(a.icp.inliers)));
      iterations_apart = std::max(iterations_apart, std::abs(a.icp.iterations - b.icp.iterations));
      EXPECT_GT(b.icp.iterations, 0) << "frame " << i;
    }
    std::printf("icp%s frame by frame: poses at most %.7f m and %.6f deg apart, residual %.2e, inliers %.2e "
                "(relative), iterations at most %d apart\n",
                noise ? " (noise)" : "", max_apart, max_angle * 180.0 / M_PI, max_residual, max_inliers,
                iterations_apart);
    EXPECT_LE(max_apart, 5e-5);
    EXPECT_LE(max_angle * 180.0 / M_PI, 0.003);
    // With noise the step criterion may stop the two loops a few steps apart (3 on the H100,
    // 2026-12-14), which moves the final residual by about 1e-3 of itself.
    EXPECT_LE(max_residual, noise ? 5e-3 : 1e-3);
    EXPECT_LE(max_inliers, 1e-3);
  }
}

// The lost cases of tracking_test.cpp on both backends: a jump (the checks
// after the loop), a plain wall (a singular system at the first step), too
// little model in view and depth all out of range (the loop does not start);
// the same state, the same number of steps, and tracking resumes alike.
TEST_F(GpuOracle, LosesTrackInTheSameCases) {
  FusionPipeline cpu(options_for(Backend::kCpu, 0.02f)), gpu(options_for(Backend::kCuda, 0.02f));
  auto both = [&](const dataset::Frame& f, std::optional<Pose> given, TrackingState expected, const char* what) {
    const FrameResult a = cpu.process(f, given);
    const FrameResult b = gpu.process(f, given);
    EXPECT_EQ(a.tracking, expected) << what;
    EXPECT_EQ(b.tracking, expected) << what;
    EXPECT_EQ(a.integrated, b.integrated) << what;
    if (expected == TrackingState::kLost) {
      EXPECT_EQ(a.icp.iterations, b.icp.iterations) << what;
      EXPECT_EQ(a.pose.translation, b.pose.translation) << what;
    }
    return std::pair{a, b};
  };
  const dataset::SyntheticSequence seq(test::synthetic_options(40, test::qvga()));
  both(seq.render(0), seq.pose(0), TrackingState::kGiven, "first frame");
  both(seq.render(39), std::nullopt, TrackingState::kLost, "jump");
  for (const float depth : {9.0f, 0.05f, std::numeric_limits<float>::quiet_NaN()}) {
    dataset::Frame far = seq.render(1);
    for (float& d : far.depth.pixels()) d = depth;
    const auto [a, b] = both(far, std::nullopt, TrackingState::kLost, "no valid depth");
    EXPECT_EQ(b.icp.iterations, 0);
  }
  both(seq.render(1), std::nullopt, TrackingState::kTracked, "back near the last pose");

  for (const float slope : {0.0f, 0.5f}) {
    FusionPipeline cpu_wall(options_for(Backend::kCpu, 0.02f)), gpu_wall(options_for(Backend::kCuda, 0.02f));
    const dataset::Frame wall = test::wall_frame(2.0f, test::qvga(), 1.0, slope);
    ASSERT_TRUE(cpu_wall.process(wall, Pose::identity()).integrated);
    ASSERT_TRUE(gpu_wall.process(wall, Pose::identity()).integrated);
    const FrameResult a = cpu_wall.process(wall), b = gpu_wall.process(wall);
    EXPECT_EQ(a.tracking, TrackingState::kLost) << "wall, slope " << slope;
    EXPECT_EQ(b.tracking, TrackingState::kLost) << "wall, slope " << slope;
    EXPECT_EQ(b.icp.iterations, 1) << "wall, slope " << slope;
    EXPECT_EQ(a.icp.iterations, b.icp.iterations) << "wall, slope " << slope;
  }

  FusionPipeline cpu_patch(options_for(Backend::kCpu, 0.02f)), gpu_patch(options_for(Backend::kCuda, 0.02f));
  const dataset::Frame patch = test::wall_frame(2.0f, test::qvga(), 0.01);
  ASSERT_TRUE(cpu_patch.process(patch, Pose::identity()).integrated);
  ASSERT_TRUE(gpu_patch.process(patch, Pose::identity()).integrated);
  const FrameResult a = cpu_patch.process(test::wall_frame(2.0f)), b = gpu_patch.process(test::wall_frame(2.0f));
  EXPECT_EQ(a.tracking, TrackingState::kLost);
  EXPECT_EQ(b.tracking, TrackingState::kLost);
  EXPECT_EQ(b.icp.iterations, 0);
}

// The depth range is applied on the device: NaN, too near and too far pixels
// are ignored as on the CPU.
TEST_F(GpuOracle, DepthOutsideTheRangeIsIgnoredAlike) {
  const dataset::SyntheticSequence seq(test::synthetic_options(small_scale() ? 2 : 6, test_camera()));
  FusionPipeline cpu(options_for(Backend::kCpu, 0.01f)), gpu(options_for(Backend::kCuda, 0.01f));
  std::mt19937 random(11);
  const float outside[] = {std::numeric_limits<float>::quiet_NaN(), 0.05f, 7.5f, -1.0f};
  dataset::Frame f;
  for (size_t i = 0; i < seq.size(); ++i) {
    seq.render_into(i, f);
    for (float& d : f.depth.pixels()) {
      if (random() % 5 == 0) d = outside[random() % 4];
    }
    const FrameResult a = cpu.process(f, f.ground_truth);
    const FrameResult b = gpu.process(f, f.ground_truth);
    EXPECT_EQ(a.visible_blocks, b.visible_blocks) << "frame " << i;
    EXPECT_EQ(a.new_blocks, b.new_blocks) << "frame " << i;
  }
  expect_same_model(cpu, gpu);
}

// Host waits of a frame: a tracked frame costs one wait more than an integrated
// one (the whole ICP loop), where it cost one per Gauss-Newton step before.
TEST_F(GpuOracle, ATrackedFrameWaitsOnceForTracking) {
  const size_t frames = small_scale() ? 6 : 20;
  const dataset::SyntheticSequence seq(test::synthetic_options(frames, test_camera()));
  FusionPipeline tracked(options_for(Backend::kCuda, 0.01f)), given(options_for(Backend::kCuda, 0.01f)),
      cpu(options_for(Backend::kCpu, 0.01f));
  uint32_t most_tracked = 0, most_given = 0;
  int steps = 0;
  size_t counted = 0;
  dataset::Frame f;
  for (size_t i = 0; i < seq.size(); ++i) {
    seq.render_into(i, f);
    const FrameResult t = tracked.process(f, i == 0 ? f.ground_truth : std::nullopt);
    const FrameResult g = given.process(f, f.ground_truth);
    EXPECT_EQ(cpu.process(f, f.ground_truth).host_waits, 0u);
    // A frame with more new blocks than one readback of the lists holds waits
    // for a second (the first frames).
    if (i == 0 || t.new_blocks > 2048 || g.new_blocks > 2048) continue;
    ASSERT_EQ(t.tracking, TrackingState::kTracked) << "frame " << i;
    std::printf("frame %zu: %u waits tracked (%d ICP steps), %u with the given pose\n", i, t.host_waits,
                t.icp.iterations, g.host_waits);
    most_tracked = std::max(most_tracked, t.host_waits);
    most_given = std::max(most_given, g.host_waits);
    steps = std::max(steps, t.icp.iterations);
    ++counted;
  }
  EXPECT_GE(counted, seq.size() / 2);
  EXPECT_GT(steps, 1);
  // Allocation and the swap-out list (which finishes the integration), and one
  // more for a frame that grows the block map; tracking adds one.
  EXPECT_LE(most_given, 3u);
  EXPECT_LE(most_tracked, 4u);
}

// Frames that move thousands of blocks at once: more swap-outs, swap-ins, new
// blocks and evictions in one frame than the CUDA backend reads back (or
// writes to host memory) with a pass's counts, so its second transfers and
// its block readback run too. The camera turns round for one frame and back.
TEST_F(GpuOracle, BurstsOfSwapsAndEvictionsMatchTheCpu) {
  const size_t frames = small_scale() ? 4 : 8;
  const dataset::SyntheticSequence seq(test::synthetic_options(frames, test::vga()));
  for (const bool evict : {false, true}) {
    auto options = [&](Backend backend) {
      FusionOptions o = options_for(backend, 0.01f);
      // One view holds ~8300 blocks: swap-out after one frame away, or only
      // eviction from a pool of about one view.
      o.swap_out_frames = evict ? 1000 : 1;
      if (evict) o.pool_blocks = 9000;
      return o;
    };
    FusionPipeline cpu(options(Backend::kCpu)), gpu(options(Backend::kCuda));
    uint32_t most_out = 0, most_in = 0, most_new = 0;
    dataset::Frame f;
    for (size_t i = 0; i < frames; ++i) {
      seq.render_into(std::min(i, frames - 3), f);
      Pose pose = *f.ground_truth;
      if (i == frames - 2) {  // looking back: the same depth, the other half of the room
        for (int r = 0; r < 3; ++r) {
          pose.rotation(r, 0) = -pose.rotation(r, 0);
          pose.rotation(r, 2) = -pose.rotation(r, 2);
        }
      }
      const FrameResult a = cpu.process(f, pose);
      const FrameResult b = gpu.process(f, pose);
      EXPECT_EQ(a.integrated, b.integrated) << "frame " << i;
      EXPECT_EQ(a.visible_blocks, b.visible_blocks) << "frame " << i;
      EXPECT_EQ(a.new_blocks, b.new_blocks) << "frame " << i;
      EXPECT_EQ(a.swapped_out, b.swapped_out) << "frame " << i;
      EXPECT_EQ(a.swapped_in, b.swapped_in) << "frame " << i;
      EXPECT_EQ(cpu.stats().host_blocks, gpu.stats().host_blocks) << "frame " << i;
      // The same blocks queued: the dirty flags of the swap-out lists agree.
      EXPECT_EQ(cpu.stream_set_size(), gpu.stream_set_size()) << "frame " << i;
      most_out = std::max(most_out, a.swapped_out);
      most_in = std::max(most_in, a.swapped_in);
      most_new = std::max(most_new, a.new_blocks);
    }
    std::printf("%s: at most %u swapped out, %u swapped in, %u new in one frame; %zu on the host\n",
                evict ? "eviction" : "swap-out", most_out, most_in, most_new, gpu.stats().host_blocks);
    // The scene must keep the bursts above the backend's readback sizes (2048).
    EXPECT_GT(most_new, 4096u);
    EXPECT_GT(most_in, 4096u);
    if (evict) {
      EXPECT_GT(gpu.stats().host_blocks, 4096u);
    } else {
      EXPECT_GT(most_out, 4096u);
    }
    EXPECT_EQ(cpu.block_count(), gpu.block_count());
    expect_same_model(cpu, gpu);
  }
}

// A frame with more blocks than the pool holds is refused, and leaves nothing
// behind: the next frames (half the image) get the same blocks as on the CPU.
TEST_F(GpuOracle, ARefusedFrameLeavesNoTrace) {
  const dataset::SyntheticSequence seq(test::synthetic_options(1, test::vga()));
  auto options = [](Backend backend) {
    FusionOptions o = options_for(backend, 0.01f);
    o.pool_blocks = 6000;  // the whole view needs ~8300 blocks, its left half ~4300
    return o;
  };
  FusionPipeline cpu(options(Backend::kCpu)), gpu(options(Backend::kCuda));
  dataset::Frame f;
  for (int i = 0; i < 3; ++i) {
    seq.render_into(0, f);
    if (i > 0) {
      for (int y = 0; y < f.intrinsics.height; ++y) {
        for (int x = f.intrinsics.width / 2; x < f.intrinsics.width; ++x) f.depth(x, y) = 0.0f;
      }
    }
    const FrameResult a = cpu.process(f, f.ground_truth);
    const FrameResult b = gpu.process(f, f.ground_truth);
    EXPECT_EQ(a.integrated, i > 0) << "frame " << i;
    EXPECT_EQ(a.integrated, b.integrated) << "frame " << i;
    EXPECT_EQ(a.pool_exhausted, b.pool_exhausted) << "frame " << i;
    if (a.integrated) {
      EXPECT_EQ(a.visible_blocks, b.visible_blocks) << "frame " << i;
      EXPECT_EQ(a.new_blocks, b.new_blocks) << "frame " << i;
    }
  }
  EXPECT_EQ(cpu.block_count(), gpu.block_count());
  EXPECT_EQ(cpu.visible_blocks(), gpu.visible_blocks());
  expect_same_model(cpu, gpu);
}

TEST_F(GpuOracle, ResetRemovesTheSameBlocks) {
  const dataset::SyntheticSequence seq(test::synthetic_options(10, test::qvga()));
  FusionPipeline cpu(options_for(Backend::kCpu, 0.02f)), gpu(options_for(Backend::kCuda, 0.02f));
  dataset::Frame f;
  for (size_t i = 0; i < seq.size(); ++i) {
    seq.render_into(i, f);
    cpu.process(f, f.ground_truth);
    gpu.process(f, f.ground_truth);
  }
  const std::vector<BlockKey> a = cpu.reset_visible(), b = gpu.reset_visible();
  EXPECT_FALSE(a.empty());
  EXPECT_EQ(a, b);
  EXPECT_EQ(cpu.block_count(), gpu.block_count());
  expect_same_model(cpu, gpu);
}

TEST_F(GpuOracle, RegionResetRemovesTheSameBlocks) {
  const dataset::SyntheticSequence seq(test::synthetic_options(10, test::qvga()));
  FusionPipeline cpu(options_for(Backend::kCpu, 0.02f)), gpu(options_for(Backend::kCuda, 0.02f));
  dataset::Frame f;
  for (size_t i = 0; i < seq.size(); ++i) {
    seq.render_into(i, f);
    cpu.process(f, f.ground_truth);
    gpu.process(f, f.ground_truth);
  }
  const auto even_x = [](BlockKey k) { return k.x() % 2 == 0; };
  const std::vector<BlockKey> a = cpu.reset_visible(even_x), b = gpu.reset_visible(even_x);
  EXPECT_FALSE(a.empty());
  EXPECT_EQ(a, b);
  EXPECT_EQ(cpu.visible_blocks(), gpu.visible_blocks());
  EXPECT_FALSE(cpu.visible_blocks().empty());
  EXPECT_EQ(cpu.block_count(), gpu.block_count());
  expect_same_model(cpu, gpu);
  seq.render_into(0, f);
  cpu.process(f, f.ground_truth);
  gpu.process(f, f.ground_truth);
  expect_same_model(cpu, gpu);
}

// A pool far smaller than the scene: eviction to host storage and swap-in keep
// every block, as on the CPU; a frame that cannot fit at all is refused.
TEST_F(GpuOracle, ASmallPoolLosesNothing) {
  dataset::SyntheticOptions so = test::synthetic_options(60, test::qvga());
  so.path.speed = 2.0f;  // ~4200 blocks over the run, at most ~2000 in one frame
  const dataset::SyntheticSequence seq(so);
  auto options = [](Backend backend) {
    FusionOptions o = test::cpu_options(0.02f);
    o.backend = backend;
    o.pool_blocks = 2600;
    o.swap_out_frames = 1000;  // only eviction frees slots
    return o;
  };
  FusionPipeline cpu(options(Backend::kCpu)), gpu(options(Backend::kCuda));
  dataset::Frame f;
  for (size_t i = 0; i < seq.size(); ++i) {
    seq.render_into(i, f);
    const FrameResult a = cpu.process(f, f.ground_truth);
    const FrameResult b = gpu.process(f, f.ground_truth);
    EXPECT_EQ(a.integrated, b.integrated) << "frame " << i;
    EXPECT_EQ(a.pool_exhausted, b.pool_exhausted) << "frame " << i;
    EXPECT_EQ(a.swapped_in, b.swapped_in) << "frame " << i;
  }
  EXPECT_GT(gpu.stats().host_blocks, 0u);
  EXPECT_GT(gpu.stats().swapped_in, 0u);
  EXPECT_EQ(cpu.stats().host_blocks, gpu.stats().host_blocks);
  expect_same_model(cpu, gpu);

  FusionOptions tiny = options(Backend::kCuda);
  tiny.pool_blocks = 16;
  FusionPipeline refused(tiny);
  seq.render_into(0, f);
  const FrameResult r = refused.process(f, f.ground_truth);
  EXPECT_TRUE(r.pool_exhausted);
  EXPECT_FALSE(r.integrated);
  EXPECT_EQ(refused.block_count(), 0u);
}

// Every wait mode reaches the device, and a pipeline gives the same model under each.
TEST(CudaWaitModes, ReachTheDeviceAndChangeNoResult) {
  ASSERT_TRUE(cuda_available()) << "fusion_gpu_tests needs a CUDA device";
  const dataset::SyntheticSequence seq(test::synthetic_options(3, test_camera()));
  std::vector<BlockRecord> first;
  for (CudaWait w : {CudaWait::kSpin, CudaWait::kYield, CudaWait::kBlock, CudaWait::kAuto}) {
    set_cuda_wait(w);
    EXPECT_EQ(cuda_wait(), w) << to_string(w);
    FusionPipeline gpu(options_for(Backend::kCuda, 0.01f));
    dataset::Frame f;
    for (size_t i = 0; i < seq.size(); ++i) {
      seq.render_into(i, f);
      EXPECT_TRUE(gpu.process(f, f.ground_truth).integrated) << to_string(w) << " frame " << i;
    }
    const std::vector<BlockRecord> blocks = gpu.blocks();
    if (first.empty()) {
      first = blocks;
      EXPECT_GT(first.size(), 0u);
      continue;
    }
    const VoxelDifference d = compare_models(first, blocks);
    EXPECT_EQ(d.key_mismatches, 0u) << to_string(w);
    EXPECT_EQ(d.max_tsdf, 0.0f) << to_string(w);
  }
}

}  // namespace
}  // namespace slamcast::fusion
