// Allocation: the block walk is exact, and the pipeline allocates precisely the
// union of every pixel's band blocks, through the map, in one frame.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <tuple>
#include <vector>

#include "common/allocation.h"
#include "fusion_test_util.h"

namespace slamcast::fusion {
namespace {

using Cell = std::tuple<int, int, int>;

// Whether the segment a -> b meets the unit cell c grown by 1e-4 (float
// rounding of the walk) on every side (slab test in double).
bool segment_meets_cell(const Vec3f& a, const Vec3f& b, const Cell& c) {
  constexpr double kSlack = 1e-4;
  double t0 = 0.0, t1 = 1.0;
  const double pa[3] = {a.x, a.y, a.z}, pb[3] = {b.x, b.y, b.z};
  const int lo[3] = {std::get<0>(c), std::get<1>(c), std::get<2>(c)};
  for (int i = 0; i < 3; ++i) {
    const double d = pb[i] - pa[i];
    if (d == 0.0) {
      if (pa[i] < lo[i] - kSlack || pa[i] > lo[i] + 1 + kSlack) return false;
      continue;
    }
    double ta = (lo[i] - kSlack - pa[i]) / d, tb = (lo[i] + 1 + kSlack - pa[i]) / d;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  return t0 <= t1;
}

// The segment passes through the cell's interior for a positive length.
bool segment_crosses_cell(const Vec3f& a, const Vec3f& b, const Cell& c) {
  double t0 = 0.0, t1 = 1.0;
  const double pa[3] = {a.x, a.y, a.z}, pb[3] = {b.x, b.y, b.z};
  const int lo[3] = {std::get<0>(c), std::get<1>(c), std::get<2>(c)};
  for (int i = 0; i < 3; ++i) {
    const double d = pb[i] - pa[i];
    if (d == 0.0) {
      if (pa[i] <= lo[i] || pa[i] >= lo[i] + 1) return false;
      continue;
    }
    double ta = (lo[i] - pa[i]) / d, tb = (lo[i] + 1 - pa[i]) / d;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  return t1 - t0 > 1e-6;
}

TEST(BlockWalk, VisitsExactlyTheCellsTheSegmentCrosses) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> pos(-20.0f, 20.0f), len(-3.5f, 3.5f);
  const int trials = test::small_scale() ? 2000 : 20000;
  for (int trial = 0; trial < trials; ++trial) {
    const Vec3f a{pos(rng), pos(rng), pos(rng)};
    const Vec3f b = a + Vec3f{len(rng), len(rng), len(rng)};
    std::vector<Cell> walked;
    detail::walk_cells(a, b, [&](const BlockCoord& c) { walked.emplace_back(c.x, c.y, c.z); });
    ASSERT_FALSE(walked.empty());
    EXPECT_EQ(walked.front(), Cell(std::floor(a.x), std::floor(a.y), std::floor(a.z)));
    EXPECT_EQ(walked.back(), Cell(std::floor(b.x), std::floor(b.y), std::floor(b.z)));
    for (size_t i = 1; i < walked.size(); ++i) {
      const int step = std::abs(std::get<0>(walked[i]) - std::get<0>(walked[i - 1])) +
                       std::abs(std::get<1>(walked[i]) - std::get<1>(walked[i - 1])) +
                       std::abs(std::get<2>(walked[i]) - std::get<2>(walked[i - 1]));
      ASSERT_EQ(step, 1) << "consecutive cells share a face";
    }
    const std::set<Cell> visited(walked.begin(), walked.end());
    ASSERT_EQ(visited.size(), walked.size()) << "each cell once";
    for (const Cell& c : visited) EXPECT_TRUE(segment_meets_cell(a, b, c)) << "trial " << trial;
    // Every cell the segment passes through (not just touches) is visited.
    for (int x = std::floor(std::min(a.x, b.x)); x <= std::floor(std::max(a.x, b.x)); ++x) {
      for (int y = std::floor(std::min(a.y, b.y)); y <= std::floor(std::max(a.y, b.y)); ++y) {
        for (int z = std::floor(std::min(a.z, b.z)); z <= std::floor(std::max(a.z, b.z)); ++z) {
          if (segment_crosses_cell(a, b, Cell(x, y, z))) {
            EXPECT_TRUE(visited.count(Cell(x, y, z))) << "trial " << trial;
          }
        }
      }
    }
  }
}

TEST(BlockWalk, AxisAlignedAndDegenerateSegments) {
  std::vector<Cell> walked;
  auto walk = [&](Vec3f a, Vec3f b) {
    walked.clear();
    detail::walk_cells(a, b, [&](const BlockCoord& c) { walked.emplace_back(c.x, c.y, c.z); });
  };
  walk({0.5f, 0.5f, 0.5f}, {0.5f, 0.5f, 0.5f});
  EXPECT_EQ(walked, std::vector<Cell>{Cell(0, 0, 0)});
  walk({0.5f, 0.5f, 0.5f}, {-2.5f, 0.5f, 0.5f});
  EXPECT_EQ(walked, (std::vector<Cell>{Cell(0, 0, 0), Cell(-1, 0, 0), Cell(-2, 0, 0), Cell(-3, 0, 0)}));
  walk({0.2f, -0.2f, 3.9f}, {0.2f, -0.2f, 4.1f});
  EXPECT_EQ(walked, (std::vector<Cell>{Cell(0, -1, 3), Cell(0, -1, 4)}));
}

// The pipeline's visible set of one frame is the union of all pixels' walks,
// and every visible block is allocated in that frame.
TEST(Allocation, AllocatesTheUnionOfAllPixelBandsInOneFrame) {
  const Intrinsics k = test::small_scale() ? test::qvga().downsampled(1) : test::qvga();
  const dataset::SyntheticSequence seq(test::synthetic_options(1, k, /*noise=*/true));
  const dataset::Frame frame = seq.render(0);
  for (float voxel : {0.01f, 0.005f}) {
    FusionOptions o = test::cpu_options(voxel);
    FusionPipeline pipeline(o);
    const FrameResult r = pipeline.process(frame, frame.ground_truth);
    ASSERT_TRUE(r.integrated);

    const detail::VolumeParams vp =
        detail::VolumeParams::make(o.voxel_size, o.truncation, o.max_weight, o.min_depth, o.max_depth);
    const detail::BandFrame band = detail::BandFrame::make(*frame.ground_truth, k, vp);
    std::vector<float> depth(frame.depth.pixels().begin(), frame.depth.pixels().end());
    for (float& d : depth) d = d >= o.min_depth && d <= o.max_depth ? d : 0.0f;
    const detail::DepthView view{depth.data(), k.width, k.height};
    std::set<uint64_t> expected;
    for (int y = 0; y < k.height; ++y) {
      for (int x = 0; x < k.width; ++x) {
        detail::visit_pixel_blocks(view, band, x, y, [&](BlockKey key) { expected.insert(key.packed()); });
      }
    }
    const std::vector<BlockKey> visible = pipeline.visible_blocks();
    std::set<uint64_t> got;
    for (BlockKey key : visible) got.insert(key.packed());
    EXPECT_EQ(got.size(), visible.size()) << "no duplicates";
    EXPECT_EQ(got, expected);
    EXPECT_EQ(r.visible_blocks, expected.size());
    EXPECT_EQ(r.new_blocks, expected.size());
    EXPECT_EQ(pipeline.block_count(), expected.size());
    std::set<uint64_t> stored;
    for (const BlockRecord& b : pipeline.blocks()) stored.insert(b.key.packed());
    EXPECT_EQ(stored, expected);
  }
}

}  // namespace
}  // namespace slamcast::fusion
