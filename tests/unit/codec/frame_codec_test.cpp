#include "slamcast/codec/frame_codec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <random>

#include "slamcast/core/error.h"
#include "slamcast/testing/expect_error.h"

namespace slamcast::codec {
namespace {

DepthImage synthetic_depth(int w, int h) {
  DepthImage d{w, h, std::vector<uint16_t>(static_cast<size_t>(w) * h)};
  std::mt19937 rng(1);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const double z = 1200 + 300 * std::sin(x * 0.02) + 2 * y + (rng() % 5);
      d.pixels[static_cast<size_t>(y) * w + x] = (x * y) % 97 == 0 ? 0 : static_cast<uint16_t>(z);
    }
  d.pixels[0] = 65535;
  return d;
}

ColourImage synthetic_colour(int w, int h) {
  ColourImage c{w, h, std::vector<uint8_t>(static_cast<size_t>(w) * h * 3)};
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      uint8_t* p = &c.rgb[(static_cast<size_t>(y) * w + x) * 3];
      p[0] = static_cast<uint8_t>(x);
      p[1] = static_cast<uint8_t>(y * 2);
      p[2] = static_cast<uint8_t>(128 + 60 * std::sin((x + y) * 0.05));
    }
  return c;
}

void expect_invalid(const std::function<void()>& f) { test_support::expect_error(f, ErrorCode::kInvalidArgument); }

TEST(FrameCodec, DepthRoundTripsLosslessInBothCodecs) {
  const DepthImage d = synthetic_depth(320, 240);
  for (DepthCodec c : {DepthCodec::kPng16, DepthCodec::kZstd}) {
    const auto bytes = encode_depth(d, c);
    EXPECT_LT(bytes.size(), d.pixels.size() * 2) << depth_codec_name(c);
    const DepthImage back = decode_depth(bytes, c);
    EXPECT_EQ(back.width, d.width);
    EXPECT_EQ(back.height, d.height);
    EXPECT_EQ(back.pixels, d.pixels);
  }
}

TEST(FrameCodec, ColourRawIsExactAndJpegIsClose) {
  const ColourImage c = synthetic_colour(160, 120);
  const ColourImage raw = decode_colour(encode_colour(c, ColourCodec::kRaw), ColourCodec::kRaw);
  EXPECT_EQ(raw.rgb, c.rgb);
  const auto jpeg = encode_colour(c, ColourCodec::kJpeg, {95, 1, 1});
  EXPECT_LT(jpeg.size(), c.rgb.size() / 3);
  const ColourImage back = decode_colour(jpeg, ColourCodec::kJpeg);
  ASSERT_EQ(back.rgb.size(), c.rgb.size());
  double err = 0;
  for (size_t i = 0; i < c.rgb.size(); ++i) err += std::abs(int(back.rgb[i]) - int(c.rgb[i]));
  EXPECT_LT(err / c.rgb.size(), 3.0);  // channel order kept (a swap would be far off)
}

// A stream's decoder keeps one image: each frame decodes as a fresh decode would, in the same
// buffer while the size stays, also after a corrupt frame and across size changes.
TEST(FrameCodec, DecodingIntoAKeptImageMatchesFreshDecodes) {
  const std::vector<std::pair<int, int>> sizes = {{320, 240}, {320, 240}, {160, 120}, {320, 240}};
  for (DepthCodec c : {DepthCodec::kPng16, DepthCodec::kZstd}) {
    DepthImage kept;
    for (size_t i = 0; i < sizes.size(); ++i) {
      DepthImage d = synthetic_depth(sizes[i].first, sizes[i].second);
      for (auto& p : d.pixels) p = static_cast<uint16_t>(p + 7 * i);
      const auto bytes = encode_depth(d, c);
      const uint16_t* before = kept.pixels.data();
      const bool same_size = i > 0 && sizes[i] == sizes[i - 1];
      decode_depth_into(bytes, c, {}, kept);
      EXPECT_EQ(kept.width, d.width);
      EXPECT_EQ(kept.height, d.height);
      EXPECT_EQ(kept.pixels, d.pixels) << depth_codec_name(c) << " frame " << i;
      if (same_size) {
        EXPECT_EQ(kept.pixels.data(), before) << "the kept buffer was replaced";
      }
      expect_invalid([&] { decode_depth_into(std::span(bytes).first(bytes.size() / 2), c, {}, kept); });
    }
  }
  ColourImage kept;
  for (size_t i = 0; i < sizes.size(); ++i) {
    ColourImage colour = synthetic_colour(sizes[i].first, sizes[i].second);
    for (auto& p : colour.rgb) p = static_cast<uint8_t>(p + 40 * i);
    const auto jpeg = encode_colour(colour, ColourCodec::kJpeg);
    const uint8_t* before = kept.rgb.data();
    const bool same_size = i > 0 && sizes[i] == sizes[i - 1];
    decode_colour_into(jpeg, ColourCodec::kJpeg, {}, kept);
    EXPECT_EQ(kept.rgb, decode_colour(jpeg, ColourCodec::kJpeg).rgb) << "frame " << i;
    if (same_size) {
      EXPECT_EQ(kept.rgb.data(), before) << "the kept buffer was replaced";
    }
    expect_invalid([&] { decode_colour_into(std::span(jpeg).first(jpeg.size() / 3), ColourCodec::kJpeg, {}, kept); });
    const auto raw = encode_colour(colour, ColourCodec::kRaw);
    ColourImage raw_kept = kept;
    decode_colour_into(raw, ColourCodec::kRaw, {}, raw_kept);
    EXPECT_EQ(raw_kept.rgb, colour.rgb);
  }
}

TEST(FrameCodec, NamesRoundTrip) {
  EXPECT_EQ(depth_codec_from_name("png16"), DepthCodec::kPng16);
  EXPECT_EQ(depth_codec_from_name(depth_codec_name(DepthCodec::kZstd)), DepthCodec::kZstd);
  EXPECT_EQ(colour_codec_from_name("jpeg"), ColourCodec::kJpeg);
  EXPECT_EQ(colour_codec_from_name(colour_codec_name(ColourCodec::kRaw)), ColourCodec::kRaw);
  expect_invalid([] { depth_codec_from_name("tiff"); });
  expect_invalid([] { colour_codec_from_name("webp"); });
}

TEST(FrameCodec, DecodersRefuseOversizedImagesBeforeDecoding) {
  const FrameLimits small{100, 100};
  const DepthImage d = synthetic_depth(120, 80);
  for (DepthCodec c : {DepthCodec::kPng16, DepthCodec::kZstd}) {
    const auto bytes = encode_depth(d, c);
    expect_invalid([&] { decode_depth(bytes, c, small); });
  }
  const ColourImage col = synthetic_colour(120, 80);
  for (ColourCodec c : {ColourCodec::kJpeg, ColourCodec::kRaw}) {
    const auto bytes = encode_colour(col, c);
    expect_invalid([&] { decode_colour(bytes, c, small); });
  }
  // A zstd depth header claiming 4096x4096 over a frame of a small image.
  auto bytes = encode_depth(synthetic_depth(16, 16), DepthCodec::kZstd);
  bytes[4] = 0x00;
  bytes[5] = 0x10;
  bytes[6] = 0x00;
  bytes[7] = 0x10;
  expect_invalid([&] { decode_depth(bytes, DepthCodec::kZstd); });
}

TEST(FrameCodec, CorruptTruncatedAndMismatchedPayloads) {
  const DepthImage d = synthetic_depth(64, 48);
  const ColourImage c = synthetic_colour(64, 48);
  for (DepthCodec codec : {DepthCodec::kPng16, DepthCodec::kZstd}) {
    auto bytes = encode_depth(d, codec);
    expect_invalid([&] { decode_depth(std::span(bytes).first(bytes.size() / 2), codec); });
    expect_invalid([&] { decode_depth(std::span(bytes).first(5), codec); });
    expect_invalid([&] { decode_depth({}, codec); });
  }
  auto zstd = encode_depth(d, DepthCodec::kZstd);
  zstd.push_back(1);
  expect_invalid([&] { decode_depth(zstd, DepthCodec::kZstd); });
  // A colour image is not a 16-bit depth image, and the other way round.
  const auto jpeg = encode_colour(c, ColourCodec::kJpeg);
  expect_invalid([&] { decode_depth(jpeg, DepthCodec::kPng16); });
  const auto png = encode_depth(d, DepthCodec::kPng16);
  expect_invalid([&] { decode_colour(png, ColourCodec::kJpeg); });
  auto raw = encode_colour(c, ColourCodec::kRaw);
  raw.pop_back();
  expect_invalid([&] { decode_colour(raw, ColourCodec::kRaw); });
  expect_invalid([&] { decode_colour(std::span(jpeg).first(jpeg.size() / 3), ColourCodec::kJpeg); });
  // Random flips inside a PNG or JPEG give an error or an image of the declared size.
  std::mt19937 rng(2);
  for (int i = 0; i < 100; ++i) {
    auto p = png;
    p[8 + rng() % (p.size() - 8)] ^= static_cast<uint8_t>(1 + rng() % 255);
    try {
      const DepthImage back = decode_depth(p, DepthCodec::kPng16);
      EXPECT_EQ(back.pixels.size(), static_cast<size_t>(back.width) * back.height);
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    }
  }
}

TEST(FrameCodec, EncoderRejectsInconsistentImages) {
  DepthImage d = synthetic_depth(8, 8);
  d.pixels.pop_back();
  expect_invalid([&] { encode_depth(d, DepthCodec::kZstd); });
  ColourImage c = synthetic_colour(8, 8);
  c.width = 0;
  expect_invalid([&] { encode_colour(c, ColourCodec::kRaw); });
  expect_invalid([&] { encode_colour(synthetic_colour(8, 8), ColourCodec::kJpeg, {0, 1, 1}); });
}

std::filesystem::path data_dir() {
  if (const char* env = std::getenv("SLAMCAST_DATA_DIR")) return env;
  return std::filesystem::path(SLAMCAST_SOURCE_DIR) / ".." / "shared" / "data";
}

std::vector<uint8_t> read_file(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

TEST(FrameCodec, SevenScenesFramesDecodeAndReencode) {
  const auto dir = data_dir() / "7scenes-300";
  ASSERT_TRUE(std::filesystem::exists(dir / "frame-000000.depth.png")) << "no test data at " << dir << " (the 7-Scenes test data; set SLAMCAST_DATA_DIR, CI has it)";
  const auto png = read_file(dir / "frame-000000.depth.png");
  const DepthImage depth = decode_depth(png, DepthCodec::kPng16);
  EXPECT_EQ(depth.width, 640);
  EXPECT_EQ(depth.height, 480);
  const auto zstd = encode_depth(depth, DepthCodec::kZstd);
  EXPECT_EQ(decode_depth(zstd, DepthCodec::kZstd).pixels, depth.pixels);
  EXPECT_LT(zstd.size(), depth.pixels.size());  // under 8 bits per pixel
  const ColourImage colour = decode_colour(read_file(dir / "frame-000000.color.jpg"), ColourCodec::kJpeg);
  EXPECT_EQ(colour.width, 640);
  EXPECT_EQ(colour.height, 480);
}

}  // namespace
}  // namespace slamcast::codec
