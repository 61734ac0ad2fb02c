// Capture messages to fusion frames: depth codecs and conversion to metres, colour codecs and
// resampling onto the depth grid, poses, and every kind of bad input.

#include <gtest/gtest.h>

#include "slamcast/codec/frame_codec.h"
#include "slamcast/core/error.h"
#include "slamcast/reconstruction/frame_decoder.h"
#include "slamcast/rpc/proto_convert.h"

namespace slamcast::reconstruction {
namespace {

constexpr int W = 64;
constexpr int H = 48;

v1::CaptureHello hello() {
  v1::CaptureHello h;
  rpc::to_proto(Intrinsics{W, H, 50.0f, 50.0f, 31.5f, 23.5f}, *h.mutable_depth_intrinsics());
  h.set_depth_scale(1000.0f);
  return h;
}

codec::DepthImage ramp() {
  codec::DepthImage depth{W, H, std::vector<uint16_t>(W * H)};
  for (int i = 0; i < W * H; ++i) depth.pixels[i] = static_cast<uint16_t>(i * 3);
  return depth;
}

v1::RgbdFrame frame(codec::DepthCodec depth_codec) {
  v1::RgbdFrame f;
  f.set_sequence(7);
  f.set_timestamp(1.5);
  const auto bytes = codec::encode_depth(ramp(), depth_codec);
  f.mutable_depth()->set_codec(depth_codec == codec::DepthCodec::kPng16 ? v1::DEPTH_CODEC_PNG16 : v1::DEPTH_CODEC_ZSTD16);
  f.mutable_depth()->set_width(W);
  f.mutable_depth()->set_height(H);
  f.mutable_depth()->set_data(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  return f;
}

void set_colour(v1::RgbdFrame& f, int w, int h, codec::ColourCodec codec) {
  codec::ColourImage image{w, h, std::vector<uint8_t>(static_cast<size_t>(w) * h * 3)};
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      uint8_t* p = &image.rgb[(static_cast<size_t>(y) * w + x) * 3];
      p[0] = static_cast<uint8_t>(x);
      p[1] = static_cast<uint8_t>(y);
      p[2] = 200;
    }
  }
  const auto bytes = codec::encode_colour(image, codec);
  auto* c = f.mutable_color();
  c->set_codec(codec == codec::ColourCodec::kJpeg ? v1::COLOR_CODEC_JPEG : v1::COLOR_CODEC_RAW_RGB8);
  c->set_width(static_cast<uint32_t>(w));
  c->set_height(static_cast<uint32_t>(h));
  c->set_data(reinterpret_cast<const char*>(bytes.data()), bytes.size());
}

void expect_invalid(const v1::RgbdFrame& f, const CaptureCamera& camera, const std::string& fragment) {
  dataset::Frame out;
  out.index = 99;
  try {
    FrameDecoder(camera).decode(f, out);
    ADD_FAILURE() << "no error; expected one mentioning " << fragment;
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << e.what();
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
  EXPECT_EQ(out.index, 99) << "a bad frame changes nothing";
}

TEST(FrameDecoder, DepthCodecsToMetresWithTheRange) {
  const CaptureCamera camera = camera_from_hello(hello(), 0.1f, 4.0f);
  for (auto codec : {codec::DepthCodec::kPng16, codec::DepthCodec::kZstd}) {
    dataset::Frame out;
    FrameDecoder(camera).decode(frame(codec), out);
    EXPECT_EQ(out.index, 7);
    EXPECT_DOUBLE_EQ(out.timestamp, 1.5);
    ASSERT_EQ(out.depth.width(), W);
    ASSERT_EQ(out.depth.height(), H);
    EXPECT_EQ(out.depth.data()[0], 0.0f);          // 0: no measurement
    EXPECT_EQ(out.depth.data()[10], 0.0f);         // 30 mm: under depth_min
    EXPECT_FLOAT_EQ(out.depth.data()[100], 0.3f);  // 300 mm
    EXPECT_EQ(out.depth.data()[W * H - 1], 0.0f) << "9.2 m is over depth_max";
    EXPECT_FALSE(out.has_color());
    EXPECT_FALSE(out.ground_truth);
  }
}

TEST(FrameDecoder, ColourOnTheDepthGridAndPose) {
  const CaptureCamera camera = camera_from_hello(hello(), 0.1f, 4.0f);
  v1::RgbdFrame f = frame(codec::DepthCodec::kZstd);
  set_colour(f, W, H, codec::ColourCodec::kRaw);
  Pose pose;
  pose.translation = {1, 2, 3};
  rpc::to_proto(pose, *f.mutable_pose());
  dataset::Frame out;
  FrameDecoder(camera).decode(f, out);
  ASSERT_TRUE(out.has_color());
  EXPECT_EQ(out.color(5, 6), (Rgb8{5, 6, 200}));
  ASSERT_TRUE(out.ground_truth);
  EXPECT_FLOAT_EQ(out.ground_truth->translation.z, 3.0f);
  // A JPEG decodes too (lossy).
  set_colour(f, W, H, codec::ColourCodec::kJpeg);
  FrameDecoder(camera).decode(f, out);
  EXPECT_NEAR(out.color(5, 6).b, 200, 8);
}

TEST(FrameDecoder, ColourOfAnotherCameraIsResampled) {
  v1::CaptureHello h = hello();
  // A colour camera of twice the resolution with the same field of view.
  rpc::to_proto(Intrinsics{2 * W, 2 * H, 100.0f, 100.0f, 63.5f, 47.5f}, *h.mutable_color_intrinsics());
  const CaptureCamera camera = camera_from_hello(h, 0.1f, 4.0f);
  v1::RgbdFrame f = frame(codec::DepthCodec::kZstd);
  set_colour(f, 2 * W, 2 * H, codec::ColourCodec::kRaw);
  dataset::Frame out;
  FrameDecoder(camera).decode(f, out);
  ASSERT_EQ(out.color.width(), W);
  // Depth pixel (10, 8) looks where colour pixel (20.5, 16.5) does: rounds to 20 or 21.
  EXPECT_NEAR(out.color(10, 8).r, 20.5, 0.6);
  EXPECT_NEAR(out.color(10, 8).g, 16.5, 0.6);
}

TEST(FrameDecoder, BadFrames) {
  const CaptureCamera camera = camera_from_hello(hello(), 0.1f, 4.0f);
  v1::RgbdFrame f = frame(codec::DepthCodec::kPng16);
  f.mutable_depth()->mutable_data()->resize(40);
  expect_invalid(f, camera, "frame.depth");
  f = frame(codec::DepthCodec::kZstd);
  f.mutable_depth()->set_width(W + 1);
  expect_invalid(f, camera, "differs from the depth intrinsics");
  f = frame(codec::DepthCodec::kZstd);
  f.mutable_depth()->set_codec(static_cast<v1::DepthCodec>(9));
  expect_invalid(f, camera, "unknown depth codec");
  f = frame(codec::DepthCodec::kZstd);
  f.clear_depth();
  expect_invalid(f, camera, "frame.depth: required");
  f = frame(codec::DepthCodec::kZstd);
  set_colour(f, W, H, codec::ColourCodec::kRaw);
  f.mutable_color()->mutable_data()->pop_back();
  expect_invalid(f, camera, "frame.color");
  f = frame(codec::DepthCodec::kZstd);
  set_colour(f, W / 2, H, codec::ColourCodec::kRaw);
  expect_invalid(f, camera, "colour intrinsics");
  f = frame(codec::DepthCodec::kZstd);
  f.mutable_pose()->add_rotation(1.0f);
  expect_invalid(f, camera, "9 values");
  f = frame(codec::DepthCodec::kZstd);
  Pose mirrored;
  mirrored.rotation.m[0] = -1.0f;
  rpc::to_proto(mirrored, *f.mutable_pose());
  expect_invalid(f, camera, "reflection");
}

// A session's one decoder, its codec images kept between frames, and Frames passed again:
// every frame decodes as with a fresh decoder, a bad frame between them changes nothing.
TEST(FrameDecoder, OneDecoderForAllOfASessionsFrames) {
  const CaptureCamera camera = camera_from_hello(hello(), 0.1f, 4.0f);
  std::vector<v1::RgbdFrame> frames;
  for (int i = 0; i < 6; ++i) {
    frames.push_back(frame(i % 2 ? codec::DepthCodec::kPng16 : codec::DepthCodec::kZstd));
    frames.back().set_sequence(static_cast<uint64_t>(i + 1));
    if (i != 3) set_colour(frames.back(), W, H, i % 3 ? codec::ColourCodec::kJpeg : codec::ColourCodec::kRaw);
  }
  FrameDecoder decoder(camera);
  dataset::Frame kept[2];
  for (size_t i = 0; i < frames.size(); ++i) {
    dataset::Frame& out = kept[i % 2];
    decoder.decode(frames[i], out);
    dataset::Frame fresh;
    FrameDecoder(camera).decode(frames[i], fresh);
    EXPECT_EQ(out.index, fresh.index);
    EXPECT_TRUE(out.depth == fresh.depth) << "frame " << i;
    EXPECT_TRUE(out.color == fresh.color) << "frame " << i;

    v1::RgbdFrame bad = frames[(i + 1) % frames.size()];
    bad.mutable_depth()->mutable_data()->resize(bad.depth().data().size() / 2);
    EXPECT_THROW(decoder.decode(bad, out), Error);
    EXPECT_TRUE(out.depth == fresh.depth) << "a bad frame changed the last good one";
  }
}

TEST(FrameDecoder, BadHellos) {
  auto invalid = [](v1::CaptureHello h, const std::string& fragment) {
    try {
      camera_from_hello(h, 0.1f, 4.0f);
      ADD_FAILURE() << "no error for " << fragment;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  v1::CaptureHello h = hello();
  h.clear_depth_intrinsics();
  invalid(h, "depth_intrinsics");
  h = hello();
  h.mutable_depth_intrinsics()->set_fx(0);
  invalid(h, "focal");
  h = hello();
  h.mutable_depth_intrinsics()->set_width(100000);
  invalid(h, "width and height");
  h = hello();
  h.set_depth_scale(-1);
  invalid(h, "depth_scale");
  h = hello();
  h.set_depth_min(3);
  h.set_depth_max(2);
  invalid(h, "depth_min");
  h = hello();
  h.set_depth_min(0.5f);
  const CaptureCamera camera = camera_from_hello(h, 0.1f, 4.0f);
  EXPECT_FLOAT_EQ(camera.depth_min, 0.5f);
  EXPECT_FLOAT_EQ(camera.depth_max, 4.0f);
  EXPECT_EQ(camera.color, camera.depth);
}

}  // namespace
}  // namespace slamcast::reconstruction
