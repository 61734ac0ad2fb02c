// Indexing of dataset folders (text files only; the image files may be empty).
#include <gtest/gtest.h>

#include <cmath>

#include "slamcast/dataset/layout.h"
#include "test_util.h"

namespace slamcast::dataset {
namespace {

using test::expect_error;
using test::TempDir;
using test::write_file;

// A TUM folder: depth at 30 Hz, rgb slightly offset, ground truth at 100 Hz from 0.1 s.
void make_tum(const std::filesystem::path& root, int frames) {
  std::string depth = "# depth maps\n# timestamp filename\n", rgb = "# color images\n";
  for (int i = 0; i < frames; ++i) {
    char t[32], c[32];
    std::snprintf(t, sizeof t, "%.6f", 100.0 + i / 30.0);
    std::snprintf(c, sizeof c, "%.6f", 100.0 + i / 30.0 + 0.004);
    depth += std::string(t) + " depth/" + t + ".png\n";
    rgb += std::string(c) + " rgb/" + c + ".png\n";
    write_file(root / "depth" / (std::string(t) + ".png"), "");
    write_file(root / "rgb" / (std::string(c) + ".png"), "");
  }
  write_file(root / "depth.txt", depth);
  write_file(root / "rgb.txt", rgb);
  std::string gt = "# ground truth\n";
  for (int i = 10; i < 100 * frames / 30 + 10; ++i) {
    char line[128];
    std::snprintf(line, sizeof line, "%.4f %.3f 0 0 0 0 0 1\n", 100.0 + i / 100.0, i / 100.0);
    gt += line;
  }
  write_file(root / "groundtruth.txt", gt);
}

TEST(TumLayout, AssociatesColourDepthAndGroundTruth) {
  TempDir dir;
  const auto root = dir / "rgbd_dataset_freiburg1_xyz";
  make_tum(root, 30);
  EXPECT_EQ(detect_layout(root), DatasetLayout::kTum);
  const DatasetIndex index = index_dataset(root);
  EXPECT_EQ(index.layout, DatasetLayout::kTum);
  EXPECT_EQ(index.intrinsics, tum_camera_intrinsics(TumCamera::kFreiburg1));  // from the folder name
  EXPECT_EQ(index.depth_conversion.scale, 5000.0f);
  EXPECT_EQ(index.depth_conversion.invalid_values, std::vector<uint16_t>{0});
  ASSERT_EQ(index.frames.size(), 30u);
  EXPECT_EQ(index.sequence_length, 30u);
  for (size_t i = 0; i < 30; ++i) {
    const FrameEntry& e = index.frames[i];
    EXPECT_EQ(e.index, static_cast<int64_t>(i));
    EXPECT_NEAR(e.timestamp, 100.0 + i / 30.0, 1e-6);
    EXPECT_EQ(e.depth.parent_path().filename(), "depth");
    EXPECT_EQ(e.color.parent_path().filename(), "rgb");
    // Ground truth starts at 100.1 s: frames before it (and within 0.02 s) have none.
    if (e.timestamp < 100.08) {
      EXPECT_FALSE(e.ground_truth) << i;
    } else {
      ASSERT_TRUE(e.ground_truth) << i;
      EXPECT_NEAR(e.ground_truth->translation.x, e.timestamp - 100.0, 0.0051) << i;  // nearest 100 Hz sample
    }
  }
}

TEST(TumLayout, SlicesByFirstStrideAndCount) {
  TempDir dir;
  make_tum(dir.path(), 30);
  DatasetOptions o;
  o.first = 3;
  o.stride = 10;
  auto index = index_dataset(dir.path(), o);
  ASSERT_EQ(index.frames.size(), 3u);
  EXPECT_EQ(index.frames[0].index, 3);
  EXPECT_EQ(index.frames[2].index, 23);
  o.count = 2;
  EXPECT_EQ(index_dataset(dir.path(), o).frames.size(), 2u);
  o = {};
  o.first = 29;
  EXPECT_EQ(index_dataset(dir.path(), o).frames.size(), 1u);
  o.first = 30;
  expect_error([&] { index_dataset(dir.path(), o); }, ErrorCode::kOutOfRange, "30 frames");
  o = {};
  o.stride = 0;
  expect_error([&] { index_dataset(dir.path(), o); }, ErrorCode::kInvalidArgument, "stride");
  o = {};
  o.stride = kAllFrames;  // no overflow past the end
  EXPECT_EQ(index_dataset(dir.path(), o).frames.size(), 1u);
}

TEST(TumLayout, DropsDepthWithoutColourAndKeepsDepthOnlyFolders) {
  TempDir dir;
  make_tum(dir.path(), 10);
  DatasetOptions tight;
  tight.max_time_difference = 0.003;  // the colour is 4 ms late: nothing pairs
  expect_error([&] { index_dataset(dir.path(), tight); }, ErrorCode::kInvalidArgument, "lists no frames");
  std::filesystem::remove(dir / "rgb.txt");
  const auto index = index_dataset(dir.path());
  ASSERT_EQ(index.frames.size(), 10u);
  EXPECT_TRUE(index.frames[0].color.empty());
  DatasetOptions no_color;
  no_color.load_color = false;
  make_tum(dir / "b", 10);
  EXPECT_TRUE(index_dataset(dir / "b", no_color).frames[5].color.empty());
}

TEST(TumLayout, IntrinsicsFilesOptionsAndDepthOverrides) {
  TempDir dir;
  make_tum(dir.path(), 5);
  write_file(dir / "calibration.txt", "500 501 320.5 240.5\n");
  auto index = index_dataset(dir.path());
  EXPECT_EQ(index.intrinsics, (Intrinsics{0, 0, 500, 501, 320.5f, 240.5f}));
  write_file(dir / "intrinsics.txt", "# w h fx fy cx cy\n320 240 250 -250 159.5 119.5\n");
  index = index_dataset(dir.path());
  EXPECT_EQ(index.intrinsics, (Intrinsics{320, 240, 250, -250, 159.5f, 119.5f}));
  EXPECT_NE(index.intrinsics_source.find("intrinsics.txt"), std::string::npos);

  DatasetOptions o;
  o.intrinsics = Intrinsics{640, 480, 1, 2, 3, 4};
  o.depth_scale = 1000.0f;
  o.invalid_depth_values = std::vector<uint16_t>{0, 1};
  o.min_depth = 0.2f;
  o.max_depth = 4.0f;
  index = index_dataset(dir.path(), o);
  EXPECT_EQ(index.intrinsics, *o.intrinsics);
  EXPECT_EQ(index.depth_conversion.scale, 1000.0f);
  EXPECT_EQ(index.depth_conversion.invalid_values, (std::vector<uint16_t>{0, 1}));
  EXPECT_EQ(index.depth_conversion.max_depth, 4.0f);
  o.depth_scale = -1.0f;
  expect_error([&] { index_dataset(dir.path(), o); }, ErrorCode::kInvalidArgument, "depth scale");
  std::filesystem::remove(dir / "intrinsics.txt");
  std::filesystem::remove(dir / "calibration.txt");
  DatasetOptions fr3;
  fr3.tum_camera = TumCamera::kFreiburg3;
  EXPECT_EQ(index_dataset(dir.path(), fr3).intrinsics, tum_camera_intrinsics(TumCamera::kFreiburg3));
  EXPECT_EQ(index_dataset(dir.path()).intrinsics, tum_camera_intrinsics(TumCamera::kDefault));
}

TEST(TumLayout, ReportsMissingAndMalformedFiles) {
  TempDir dir;
  make_tum(dir.path(), 5);
  std::filesystem::remove(dir.path() / "depth" / "100.066667.png");
  expect_error([&] { index_dataset(dir.path()); }, ErrorCode::kNotFound, "100.066667.png");
  DatasetOptions later;
  later.first = 3;  // the slice does not need the missing frame
  EXPECT_EQ(index_dataset(dir.path(), later).frames.size(), 2u);

  write_file(dir / "depth.txt", "# x\n100.0 depth/a.png\n100.1 depth/b.png extra\n");
  expect_error([&] { index_dataset(dir.path()); }, ErrorCode::kInvalidArgument, "depth.txt' line 3");
  write_file(dir / "depth.txt", "abc depth/a.png\n");
  expect_error([&] { index_dataset(dir.path()); }, ErrorCode::kInvalidArgument, "'abc' is not a number");
  make_tum(dir / "g", 5);
  write_file(dir / "g" / "groundtruth.txt", "100.0 0 0 0 0 0 0\n");
  expect_error([&] { index_dataset(dir / "g"); }, ErrorCode::kInvalidArgument, "groundtruth.txt' line 1");
  write_file(dir / "i" / "depth.txt", "");
  expect_error([&] { index_dataset(dir / "i"); }, ErrorCode::kInvalidArgument, "lists no frames");
}

TEST(IclNuimLayout, IsDetectedWithItsNegativeFyIntrinsics) {
  TempDir dir;
  const auto root = dir / "living_room_traj0_frei_png";
  // ICL-NUIM's associations.txt lists depth first; its ground truth is a *.gt.freiburg file.
  std::string assoc, gt;
  for (int i = 0; i < 8; ++i) {
    const std::string n = std::to_string(i);
    assoc += n + " depth/" + n + ".png " + n + " rgb/" + n + ".png\n";
    gt += n + " 0 " + std::to_string(0.01 * i) + " 0 0 0 0 1\n";
    write_file(root / "depth" / (n + ".png"), "");
    write_file(root / "rgb" / (n + ".png"), "");
  }
  write_file(root / "associations.txt", assoc);
  write_file(root / "livingRoom0.gt.freiburg", gt);
  EXPECT_EQ(detect_layout(root), DatasetLayout::kIclNuim);
  const auto index = index_dataset(root);
  EXPECT_EQ(index.layout, DatasetLayout::kIclNuim);
  EXPECT_EQ(index.intrinsics, (Intrinsics{640, 480, 481.20f, -480.00f, 319.5f, 239.5f}));
  EXPECT_EQ(index.depth_conversion.scale, 5000.0f);
  ASSERT_EQ(index.frames.size(), 8u);
  EXPECT_EQ(index.frames[3].depth.filename(), "3.png");
  EXPECT_EQ(index.frames[3].depth.parent_path().filename(), "depth");
  EXPECT_EQ(index.frames[3].color.parent_path().filename(), "rgb");
  ASSERT_TRUE(index.frames[3].ground_truth);
  EXPECT_NEAR(index.frames[3].ground_truth->translation.y, 0.03f, 1e-6f);

  // associate.py's order (rgb first) is read too, and a plain folder name with a
  // .gt.freiburg file is still ICL-NUIM.
  const auto other = dir / "office";
  write_file(other / "associations.txt", "0.5 rgb/0.png 0.5 depth/0.png\n");
  write_file(other / "depth" / "0.png", "");
  write_file(other / "rgb" / "0.png", "");
  write_file(other / "traj.gt.freiburg", "0.5 0 0 0 0 0 0 1\n");
  const auto o = index_dataset(other);
  EXPECT_EQ(o.layout, DatasetLayout::kIclNuim);
  EXPECT_EQ(o.frames[0].depth.parent_path().filename(), "depth");
  EXPECT_TRUE(o.frames[0].ground_truth);
  std::filesystem::remove(other / "traj.gt.freiburg");
  EXPECT_EQ(detect_layout(other), DatasetLayout::kTum);
  DatasetOptions icl;
  icl.layout = DatasetLayout::kIclNuim;
  EXPECT_EQ(index_dataset(other, icl).intrinsics.fy, -480.0f);
}

// A 7-Scenes folder of n frames with pose files.
void make_seven_scenes(const std::filesystem::path& root, int n) {
  for (int i = 0; i < n; ++i) {
    char base[32];
    std::snprintf(base, sizeof base, "frame-%06d", i);
    write_file(root / (std::string(base) + ".depth.png"), "");
    write_file(root / (std::string(base) + ".color.jpg"), "");
    write_file(root / (std::string(base) + ".pose.txt"),
               "1 0 0 " + std::to_string(i * 0.1) + "\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
  }
  write_file(root / "camera-intrinsics.txt", "585 0 320\n0 585 240\n0 0 1\n");
}

TEST(SevenScenesLayout, ReadsPosesIntrinsicsAndSlices) {
  TempDir dir;
  make_seven_scenes(dir.path(), 12);
  EXPECT_EQ(detect_layout(dir.path()), DatasetLayout::kSevenScenes);
  DatasetOptions o;
  o.stride = 5;
  const auto index = index_dataset(dir.path(), o);
  EXPECT_EQ(index.layout, DatasetLayout::kSevenScenes);
  EXPECT_EQ(index.intrinsics, (Intrinsics{0, 0, 585, 585, 320, 240}));  // size from the images
  EXPECT_EQ(index.depth_conversion.scale, 1000.0f);
  EXPECT_EQ(index.depth_conversion.invalid_values, (std::vector<uint16_t>{0, 65535}));
  ASSERT_EQ(index.frames.size(), 3u);
  EXPECT_EQ(index.frames[2].index, 10);
  EXPECT_NEAR(index.frames[2].timestamp, 10 / 30.0, 1e-12);
  EXPECT_EQ(index.frames[2].color.filename(), "frame-000010.color.jpg");
  ASSERT_TRUE(index.frames[2].ground_truth);
  EXPECT_NEAR(index.frames[2].ground_truth->translation.x, 1.0f, 1e-6f);

  std::filesystem::remove(dir / "camera-intrinsics.txt");
  EXPECT_EQ(index_dataset(dir.path()).intrinsics, (Intrinsics{640, 480, 585, 585, 320, 240}));
}

TEST(SevenScenesLayout, TrackingFailuresHaveNoPoseAndBadFilesAreReported) {
  TempDir dir;
  make_seven_scenes(dir.path(), 4);
  write_file(dir / "frame-000001.pose.txt", "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n0 0 0 1\n");
  const auto index = index_dataset(dir.path());
  EXPECT_TRUE(index.frames[0].ground_truth);
  EXPECT_FALSE(index.frames[1].ground_truth);
  expect_error([&] { read_pose_matrix_file(dir / "frame-000001.pose.txt"); }, ErrorCode::kInvalidArgument,
               "non-finite");
  write_file(dir / "frame-000002.pose.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n");
  expect_error([&] { index_dataset(dir.path()); }, ErrorCode::kInvalidArgument, "frame-000002.pose.txt': expected a 4x4");
  write_file(dir / "frame-000002.pose.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n");
  expect_error([&] { index_dataset(dir.path()); }, ErrorCode::kInvalidArgument, "last row");
  make_seven_scenes(dir / "b", 3);
  std::filesystem::remove(dir / "b" / "frame-000002.color.jpg");
  expect_error([&] { index_dataset(dir / "b"); }, ErrorCode::kNotFound, "frame-000002.color.jpg");
  write_file(dir / "b" / "camera-intrinsics.txt", "585 0 320\n0 585 240\n0 1 1\n");
  expect_error([&] { index_dataset(dir / "b"); }, ErrorCode::kInvalidArgument, "3x3");
  DatasetOptions tum;
  tum.layout = DatasetLayout::kTum;
  expect_error([&] { index_dataset(dir.path(), tum); }, ErrorCode::kInvalidArgument, "not TUM");
}

TEST(Layout, UnknownAndMissingFolders) {
  TempDir dir;
  expect_error([&] { detect_layout(dir / "nowhere"); }, ErrorCode::kNotFound, "nowhere");
  write_file(dir / "readme.txt", "hello");
  expect_error([&] { index_dataset(dir.path()); }, ErrorCode::kInvalidArgument, "no dataset layout recognised");
}

TEST(IntrinsicsFile, FormatsAndErrors) {
  TempDir dir;
  const Intrinsics k{640, 480, 481.2f, -480.0f, 319.5f, 239.5f};
  write_intrinsics_file(dir / "k.txt", k);
  EXPECT_EQ(read_intrinsics_file(dir / "k.txt"), k);
  write_file(dir / "k9.txt", "585 0 320 0 -585 240 0 0 1");
  EXPECT_EQ(read_intrinsics_file(dir / "k9.txt"), (Intrinsics{0, 0, 585, -585, 320, 240}));
  write_file(dir / "bad.txt", "1 2 3");
  expect_error([&] { read_intrinsics_file(dir / "bad.txt"); }, ErrorCode::kInvalidArgument, "got 3 numbers");
  write_file(dir / "zero.txt", "640 480 0 500 320 240");
  expect_error([&] { read_intrinsics_file(dir / "zero.txt"); }, ErrorCode::kInvalidArgument, "non-zero");
  write_file(dir / "size.txt", "640.5 480 500 500 320 240");
  expect_error([&] { read_intrinsics_file(dir / "size.txt"); }, ErrorCode::kInvalidArgument, "positive integers");
  expect_error([&] { read_intrinsics_file(dir / "none.txt"); }, ErrorCode::kNotFound, "none.txt");
}

}  // namespace
}  // namespace slamcast::dataset
