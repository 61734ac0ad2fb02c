// The packed frame file of the GPU benchmark (benchmarks/fusion/frame_pack.h):
// what write_frame_pack writes, read_frame_pack reads back (depth to the
// millimetre, colour subsampled, poses and timestamps exact), and damaged files
// are refused.

#include "frame_pack.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <unistd.h>

#include "fusion_test_util.h"

namespace slamcast::fusion {
namespace {

class FramePack : public ::testing::Test {
 protected:
  void SetUp() override {
    const dataset::SyntheticSequence seq(test::synthetic_options(3, test::qvga(), true));
    for (size_t i = 0; i < seq.size(); ++i) frames_.push_back(seq.render(i));
    file_ = std::filesystem::temp_directory_path() / ("slamcast-frame-pack-" + std::to_string(getpid()) + ".scfp");
  }
  void TearDown() override { std::filesystem::remove(file_); }

  std::vector<dataset::Frame> frames_;
  std::filesystem::path file_;
};

TEST_F(FramePack, ReadsBackWhatWasWritten) {
  constexpr int kStep = 2;
  bench::write_frame_pack(file_, frames_, kStep, 3);
  const std::vector<dataset::Frame> back = bench::read_frame_pack(file_);
  ASSERT_EQ(back.size(), frames_.size());
  for (size_t i = 0; i < frames_.size(); ++i) {
    const dataset::Frame& in = frames_[i];
    const dataset::Frame& out = back[i];
    EXPECT_EQ(out.index, static_cast<int64_t>(i));
    EXPECT_TRUE(out.intrinsics == in.intrinsics);
    EXPECT_EQ(out.timestamp, in.timestamp);
    ASSERT_TRUE(out.ground_truth.has_value());
    for (int m = 0; m < 9; ++m) EXPECT_EQ(out.ground_truth->rotation.m[m], in.ground_truth->rotation.m[m]);
    EXPECT_EQ(out.ground_truth->translation.x, in.ground_truth->translation.x);
    EXPECT_EQ(out.ground_truth->translation.y, in.ground_truth->translation.y);
    EXPECT_EQ(out.ground_truth->translation.z, in.ground_truth->translation.z);
    const auto d_in = in.depth.pixels(), d_out = out.depth.pixels();
    ASSERT_EQ(d_in.size(), d_out.size());
    size_t valid = 0, holes = 0;
    for (size_t p = 0; p < d_in.size(); ++p) {
      if (d_in[p] > 0.0f) {
        ++valid;
        ASSERT_LE(std::abs(d_out[p] - d_in[p]), 0.0005f + 1e-6f) << "pixel " << p;
      } else {
        ++holes;
        ASSERT_EQ(d_out[p], 0.0f) << "pixel " << p;
      }
    }
    EXPECT_GT(valid, d_in.size() / 2);
    EXPECT_GT(holes, 0u);  // the noise model punches holes: they must stay holes
    for (int y = 0; y < in.intrinsics.height; ++y) {
      for (int x = 0; x < in.intrinsics.width; ++x) {
        ASSERT_TRUE(out.color(x, y) == in.color(x - x % kStep, y - y % kStep)) << x << "," << y;
      }
    }
  }
}

TEST_F(FramePack, RefusesDamagedFiles) {
  bench::write_frame_pack(file_, frames_, 4, 1);
  std::string bytes;
  {
    std::ifstream in(file_, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  ASSERT_GT(bytes.size(), 64u);
  {
    std::ofstream out(file_, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  }
  EXPECT_THROW(bench::read_frame_pack(file_), std::runtime_error);
  std::filesystem::remove(file_);
  EXPECT_THROW(bench::read_frame_pack(file_), std::runtime_error);
}

TEST_F(FramePack, RefusesFramesItCannotPack) {
  EXPECT_THROW(bench::write_frame_pack(file_, {}, 2), std::runtime_error);
  std::vector<dataset::Frame> no_color = frames_;
  no_color[1].color = dataset::ColorImage();
  EXPECT_THROW(bench::write_frame_pack(file_, no_color, 2), std::runtime_error);
}

}  // namespace
}  // namespace slamcast::fusion
