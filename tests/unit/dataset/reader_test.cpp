// Readers and writers of image datasets (slamcast::dataset, OpenCV).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "slamcast/dataset/dataset.h"
#include "slamcast/dataset/image_io.h"
#include "slamcast/dataset/synthetic_sequence.h"
#include "slamcast/dataset/tum_writer.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace slamcast::dataset {
namespace {

using test::expect_error;
using test::TempDir;

fs::path seven_scenes() {
  const fs::path dir = test::data_dir() / "7scenes-300";
  // CI has the data: a missing folder is a failure, not a skip.
  EXPECT_TRUE(fs::is_directory(dir)) << "test data missing: " << dir << " (set SLAMCAST_DATA_DIR)";
  return dir;
}

Pose read_pose_independently(const fs::path& file) {
  std::ifstream in(file);
  double m[16];
  for (double& v : m) in >> v;
  EXPECT_TRUE(in) << file;
  return Pose::from_matrix4(m);
}

TEST(SevenScenes, FirstHundredFramesHaveTheirSizesDepthsAndPoses) {
  const fs::path dir = seven_scenes();
  ASSERT_TRUE(fs::is_directory(dir));
  DatasetOptions o;
  o.count = 100;
  const Dataset data = open_dataset(dir, o);
  EXPECT_EQ(data.layout(), DatasetLayout::kSevenScenes);
  EXPECT_EQ(data.intrinsics(), (Intrinsics{640, 480, 585, 585, 320, 240}));
  EXPECT_EQ(data.index().sequence_length, 300u);
  ASSERT_EQ(data.size(), 100u);
  const std::vector<Frame> frames = data.read_all();
  ASSERT_EQ(frames.size(), 100u);
  for (size_t i = 0; i < frames.size(); ++i) {
    const Frame& f = frames[i];
    EXPECT_EQ(f.index, static_cast<int64_t>(i));
    EXPECT_NEAR(f.timestamp, i / 30.0, 1e-12);
    ASSERT_EQ(f.depth.width(), 640);
    ASSERT_EQ(f.depth.height(), 480);
    ASSERT_EQ(f.color.width(), 640);
    ASSERT_EQ(f.color.height(), 480);
    ASSERT_TRUE(f.ground_truth);
    std::vector<float> valid;
    for (float z : f.depth.pixels()) {
      if (z > 0) valid.push_back(z);
    }
    // Kinect v1 indoors: most pixels valid, depths of a room, none of the 65535 marker left.
    EXPECT_GT(valid.size(), f.depth.pixel_count() / 2) << i;
    ASSERT_FALSE(valid.empty());
    std::nth_element(valid.begin(), valid.begin() + valid.size() / 2, valid.end());
    const float median = valid[valid.size() / 2];
    EXPECT_GT(median, 0.5f) << i;
    EXPECT_LT(median, 4.0f) << i;
    EXPECT_LT(*std::max_element(valid.begin(), valid.end()), 65.535f) << i;
    double brightness = 0;
    for (const Rgb8& c : f.color.pixels()) brightness += (c.r + c.g + c.b) / 3.0;
    brightness /= static_cast<double>(f.color.pixel_count());
    EXPECT_GT(brightness, 20.0) << i;
    EXPECT_LT(brightness, 235.0) << i;
  }
  // The depth is the raw PNG in millimetres, and frame 0's pose is the file's.
  const RawDepthImage raw = read_depth_image(dir / "frame-000000.depth.png");
  for (size_t k = 0; k < raw.pixel_count(); ++k) {
    const uint16_t r = raw.data()[k];
    const float expected = (r == 0 || r == 65535) ? 0.0f : r / 1000.0f;
    ASSERT_FLOAT_EQ(frames[0].depth.data()[k], expected) << k;
  }
  const Pose file_pose = read_pose_independently(dir / "frame-000000.pose.txt");
  for (int k = 0; k < 9; ++k) EXPECT_EQ(frames[0].ground_truth->rotation.m[k], file_pose.rotation.m[k]);
  EXPECT_EQ(frames[0].ground_truth->translation, file_pose.translation);
  EXPECT_NEAR(frames[0].ground_truth->translation.x, -0.34045634f, 1e-7f);
}

TEST(SevenScenes, EveryTenthFrameAndDepthOptions) {
  const fs::path dir = seven_scenes();
  ASSERT_TRUE(fs::is_directory(dir));
  DatasetOptions o;
  o.stride = 10;
  o.min_depth = 1.0f;
  o.max_depth = 2.0f;
  o.load_color = false;
  const Dataset data = open_dataset(dir, o);
  ASSERT_EQ(data.size(), 30u);
  const Frame f = data.read(29);
  EXPECT_EQ(f.index, 290);
  EXPECT_FALSE(f.has_color());
  EXPECT_GT(f.valid_depth_count(), 0u);
  for (float z : f.depth.pixels()) {
    if (z > 0) {
      ASSERT_TRUE(z >= 1.0f && z <= 2.0f) << z;
    }
  }
  const Pose file_pose = read_pose_independently(dir / "frame-000290.pose.txt");
  EXPECT_EQ(f.ground_truth->translation, file_pose.translation);
  expect_error([&] { data.read(30); }, ErrorCode::kOutOfRange, "frame 30");
}

SyntheticOptions small_sequence(size_t frames, Intrinsics k = {64, 48, 52.5f, 52.5f, 31.5f, 23.5f}) {
  SyntheticOptions o;
  o.frames = frames;
  o.render.intrinsics = k;
  o.start_time = 1305031102.175304;  // TUM-like absolute timestamps
  return o;
}

TEST(TumReader, ReadsBackAWrittenSyntheticSequence) {
  TempDir dir;
  SyntheticOptions o = small_sequence(12, {320, 240, 262.5f, 262.5f, 159.5f, 119.5f});
  o.render.noise = DepthNoise::kinect(3);
  const SyntheticSequence seq(o);
  SyntheticWriteOptions w;
  w.surface_spacing = 0.1f;
  write_synthetic_sequence(dir / "room", seq, w);

  const Dataset data = open_dataset(dir / "room");
  EXPECT_EQ(data.layout(), DatasetLayout::kTum);
  EXPECT_EQ(data.intrinsics(), seq.intrinsics());
  ASSERT_EQ(data.size(), 12u);
  for (size_t i = 0; i < data.size(); ++i) {
    const Frame back = data.read(i);
    const Frame truth = seq.render(i);
    EXPECT_EQ(back.index, static_cast<int64_t>(i));
    EXPECT_NEAR(back.timestamp, truth.timestamp, 1e-6);
    ASSERT_TRUE(back.ground_truth);
    EXPECT_LT(norm(back.ground_truth->translation - truth.ground_truth->translation), 1e-6f);
    for (int k = 0; k < 9; ++k) EXPECT_NEAR(back.ground_truth->rotation.m[k], truth.ground_truth->rotation.m[k], 1e-6f);
    EXPECT_EQ(back.color, truth.color);  // PNG is lossless
    for (size_t k = 0; k < truth.depth.pixel_count(); ++k) {
      const float z = truth.depth.data()[k];
      const float zb = back.depth.data()[k];
      if (z == 0.0f || z > 65535.0f / 5000.0f) {
        ASSERT_EQ(zb, 0.0f);
      } else {
        ASSERT_NEAR(zb, z, 0.5f / 5000.0f + 1e-6f) << i << " " << k;
      }
    }
  }
  // surface.ply: a binary PLY of the scene's surface sample.
  const auto samples = seq.scene().sample_surface(0.1f);
  std::ifstream ply(dir / "room" / "surface.ply", std::ios::binary);
  std::string line, header;
  while (std::getline(ply, line) && line != "end_header") header += line + "\n";
  EXPECT_NE(header.find("element vertex " + std::to_string(samples.size()) + "\n"), std::string::npos) << header;
  EXPECT_NE(header.find("format binary_little_endian 1.0"), std::string::npos);
  const auto data_start = ply.tellg();
  ply.seekg(0, std::ios::end);
  EXPECT_EQ(static_cast<size_t>(ply.tellg() - data_start), samples.size() * 27);
  ply.seekg(data_start);
  float first[6];
  ply.read(reinterpret_cast<char*>(first), sizeof first);
  EXPECT_EQ(first[0], samples[0].position.x);
  EXPECT_EQ(first[5], samples[0].normal.z);

  // Writing over an existing dataset is refused.
  expect_error([&] { TumWriter(dir / "room", seq.intrinsics()); }, ErrorCode::kAlreadyExists, "already exists");
}

TEST(TumReader, IclNuimStyleNegativeFyRoundTripsOntoTheTrueSurface) {
  TempDir dir;
  const Intrinsics icl = tum_camera_intrinsics(TumCamera::kIclNuim);
  const SyntheticSequence seq(small_sequence(4, icl));
  const fs::path root = dir / "living_room_synthetic";
  SyntheticWriteOptions w;
  w.surface_spacing = 0;
  write_synthetic_sequence(root, seq, w);
  fs::remove(root / "intrinsics.txt");  // the ICL-NUIM defaults must take over
  const Dataset data = open_dataset(root);
  EXPECT_EQ(data.layout(), DatasetLayout::kIclNuim);
  EXPECT_EQ(data.intrinsics(), icl);
  const Frame f = data.read(3);
  const Intrinsics& k = f.intrinsics;
  size_t checked = 0;
  for (int y = 0; y < k.height; y += 9)
    for (int x = 0; x < k.width; x += 9) {
      const float z = f.depth(x, y);
      ASSERT_GT(z, 0.0f);
      const Vec3f p = *f.ground_truth * k.unproject(float(x), float(y), z);
      ASSERT_NEAR(seq.scene().signed_distance(p), 0.0f, 2e-4f) << x << "," << y;
      ++checked;
    }
  EXPECT_GT(checked, 3000u);
}

TEST(TumReader, SizeFromTheImagesWhenTheCalibrationHasNone) {
  TempDir dir;
  const SyntheticSequence seq(small_sequence(2));
  write_synthetic_sequence(dir / "s", seq, {5000.0f, 0.0f});
  fs::remove(dir / "s" / "intrinsics.txt");
  test::write_file(dir / "s" / "calibration.txt", "52.5 52.5 31.5 23.5\n");
  const Dataset data = open_dataset(dir / "s");
  EXPECT_EQ(data.intrinsics(), seq.intrinsics());
  DatasetOptions o;
  o.load_color = false;
  EXPECT_FALSE(open_dataset(dir / "s", o).read(0).has_color());
}

TEST(TumReader, ReadAllEqualsReadingOneByOne) {
  TempDir dir;
  const SyntheticSequence seq(small_sequence(9));
  write_synthetic_sequence(dir / "s", seq, {5000.0f, 0.0f});
  const Dataset data = open_dataset(dir / "s");
  ThreadPool pool(3);
  const auto all = data.read_all(pool);
  ASSERT_EQ(all.size(), 9u);
  for (size_t i = 0; i < all.size(); ++i) {
    const Frame one = data.read(i);
    EXPECT_EQ(all[i].depth, one.depth);
    EXPECT_EQ(all[i].color, one.color);
    EXPECT_EQ(all[i].index, one.index);
  }
}

TEST(TumReader, CorruptMissingAndMismatchedImagesGiveClearErrors) {
  TempDir dir;
  const SyntheticSequence seq(small_sequence(6));
  write_synthetic_sequence(dir / "s", seq, {5000.0f, 0.0f});
  const Dataset data = open_dataset(dir / "s");
  const FrameEntry& e1 = data.index().frames[1];
  const FrameEntry& e2 = data.index().frames[2];
  const FrameEntry& e3 = data.index().frames[3];
  const FrameEntry& e4 = data.index().frames[4];
  const FrameEntry& e5 = data.index().frames[5];

  test::write_file(e1.depth, "\x89PNG\r\n\x1a\n this is not a PNG");
  expect_error([&] { data.read(1); }, ErrorCode::kInvalidArgument, e1.depth.filename().string());
  cv::imwrite(e2.depth.string(), cv::Mat(48, 64, CV_8UC1, cv::Scalar(10)));
  expect_error([&] { data.read(2); }, ErrorCode::kInvalidArgument, "8-bit");
  cv::imwrite(e3.depth.string(), cv::Mat(100, 100, CV_16UC1, cv::Scalar(1000)));
  expect_error([&] { data.read(3); }, ErrorCode::kInvalidArgument, "is 100x100");
  cv::imwrite(e4.depth.string(), cv::Mat(48, 64, CV_16UC3, cv::Scalar(1000, 1000, 1000)));
  expect_error([&] { data.read(4); }, ErrorCode::kInvalidArgument, "3 channels");
  cv::imwrite(e5.color.string(), cv::Mat(24, 32, CV_8UC3, cv::Scalar(1, 2, 3)));
  expect_error([&] { data.read(5); }, ErrorCode::kInvalidArgument, "colour image");
  fs::remove(data.index().frames[0].depth);
  expect_error([&] { data.read(0); }, ErrorCode::kNotFound, data.index().frames[0].depth.filename().string());
  expect_error([&] { open_dataset(dir / "nowhere"); }, ErrorCode::kNotFound, "nowhere");
}

TEST(TumWriter, ConvertsAnyFrameSourceToTheTumLayout) {
  const fs::path dir = seven_scenes();
  ASSERT_TRUE(fs::is_directory(dir));
  DatasetOptions o;
  o.stride = 50;
  const Dataset seven = open_dataset(dir, o);
  TempDir out;
  write_tum_dataset(out / "tum", seven, 5000.0f);
  const Dataset tum = open_dataset(out / "tum");
  EXPECT_EQ(tum.layout(), DatasetLayout::kTum);
  EXPECT_EQ(tum.intrinsics(), seven.intrinsics());
  ASSERT_EQ(tum.size(), seven.size());
  for (size_t i = 0; i < tum.size(); ++i) {
    const Frame a = seven.read(i), b = tum.read(i);
    EXPECT_NEAR(a.timestamp, b.timestamp, 1e-6);
    EXPECT_EQ(a.color, b.color);
    for (size_t k = 0; k < a.depth.pixel_count(); ++k) ASSERT_NEAR(a.depth.data()[k], b.depth.data()[k], 1e-4f);
    EXPECT_LT(norm(a.ground_truth->translation - b.ground_truth->translation), 1e-6f);
  }
}

TEST(TumWriter, RefusesFramesThatDoNotFitTheSequence) {
  TempDir dir;
  const SyntheticSequence seq(small_sequence(2));
  TumWriter writer(dir / "w", seq.intrinsics());
  Frame f = seq.render(0);
  writer.write(f);
  expect_error([&] { writer.write(f); }, ErrorCode::kInvalidArgument, "two frames at timestamp");
  Frame other = seq.render(1);
  other.intrinsics.fx += 1;
  expect_error([&] { writer.write(other); }, ErrorCode::kInvalidArgument, "other intrinsics");
  other = seq.render(1);
  other.color.resize(3, 3);
  expect_error([&] { writer.write(other); }, ErrorCode::kInvalidArgument, "differ in size");
  writer.finish();
  expect_error([&] { writer.write(seq.render(1)); }, ErrorCode::kFailedPrecondition, "after finish");
  EXPECT_EQ(open_dataset(dir / "w").size(), 1u);
}

TEST(ImageIo, ColourIsRgbAndDepthIsSixteenBit) {
  TempDir dir;
  // OpenCV stores BGR: blue 10, green 20, red 30.
  cv::imwrite((dir / "c.png").string(), cv::Mat(2, 3, CV_8UC3, cv::Scalar(10, 20, 30)));
  const ColorImage c = read_color_image(dir / "c.png");
  ASSERT_EQ(c.width(), 3);
  EXPECT_EQ(c(2, 1), (Rgb8{30, 20, 10}));
  write_color_png(dir / "c2.png", c);
  EXPECT_EQ(read_color_image(dir / "c2.png"), c);
  cv::imwrite((dir / "c.jpg").string(), cv::Mat(8, 8, CV_8UC3, cv::Scalar(0, 0, 200)));
  const Rgb8 jpeg = read_color_image(dir / "c.jpg")(4, 4);
  EXPECT_NEAR(jpeg.r, 200, 3);
  EXPECT_NEAR(jpeg.b, 0, 3);

  RawDepthImage d(5, 4, 0);
  d(4, 3) = 65535;
  d(1, 2) = 1234;
  write_depth_png(dir / "d.png", d, 9);
  EXPECT_EQ(read_depth_image(dir / "d.png"), d);
  expect_error([&] { read_depth_image(dir / "c.png"); }, ErrorCode::kInvalidArgument, "3 channels");
  expect_error([&] { read_color_image(dir / "none.png"); }, ErrorCode::kNotFound, "none.png");
  expect_error([&] { write_depth_png(dir / "e.png", RawDepthImage()); }, ErrorCode::kInvalidArgument, "empty");
  expect_error([&] { write_depth_png(dir / "f.png", d, 12); }, ErrorCode::kInvalidArgument, "compression");
  expect_error([&] { write_depth_png(dir / "no" / "such" / "dir.png", d); }, ErrorCode::kInvalidArgument, "dir.png");
}

}  // namespace
}  // namespace slamcast::dataset
