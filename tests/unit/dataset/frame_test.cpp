#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "slamcast/dataset/frame.h"
#include "slamcast/dataset/image.h"
#include "test_util.h"

namespace slamcast::dataset {
namespace {

using test::expect_error;

TEST(Image, StoresRowsTightlyAndReusesTheAllocation) {
  Image<uint16_t> img(4, 3, 7);
  EXPECT_EQ(img.width(), 4);
  EXPECT_EQ(img.height(), 3);
  EXPECT_EQ(img.pixel_count(), 12u);
  img(2, 1) = 42;
  EXPECT_EQ(img.row(1)[2], 42);
  EXPECT_EQ(img.data()[1 * 4 + 2], 42);
  const uint16_t* before = img.data();
  img.resize(3, 2, 1);
  EXPECT_EQ(img.data(), before);  // smaller: same buffer
  EXPECT_EQ(img(2, 1), 1);
  EXPECT_EQ(img, Image<uint16_t>(3, 2, 1));
  expect_error([] { Image<float>(-1, 3); }, ErrorCode::kInvalidArgument, "negative");
  EXPECT_TRUE(Image<float>().empty());
}

TEST(DepthConversion, AppliesScaleInvalidValuesAndRange) {
  DepthConversion c;
  c.scale = 5000.0f;
  EXPECT_FLOAT_EQ(c.to_metres(5000), 1.0f);
  EXPECT_FLOAT_EQ(c.to_metres(12345), 12345.0f / 5000.0f);
  EXPECT_EQ(c.to_metres(0), 0.0f);

  c.scale = 1000.0f;
  c.invalid_values = {0, 65535};
  EXPECT_EQ(c.to_metres(65535), 0.0f);
  EXPECT_FLOAT_EQ(c.to_metres(65534), 65.534f);

  c.min_depth = 0.5f;
  c.max_depth = 2.0f;
  EXPECT_EQ(c.to_metres(499), 0.0f);
  EXPECT_FLOAT_EQ(c.to_metres(500), 0.5f);
  EXPECT_FLOAT_EQ(c.to_metres(2000), 2.0f);
  EXPECT_EQ(c.to_metres(2001), 0.0f);

  // The bulk conversion agrees with the scalar one on every raw value.
  std::vector<uint16_t> raw(65536);
  for (size_t i = 0; i < raw.size(); ++i) raw[i] = static_cast<uint16_t>(i);
  std::vector<float> metres(raw.size());
  c.to_metres(raw, metres);
  for (size_t i = 0; i < raw.size(); ++i) ASSERT_EQ(metres[i], c.to_metres(raw[i])) << i;
  std::vector<float> short_out(3);
  expect_error([&] { c.to_metres(raw, short_out); }, ErrorCode::kInvalidArgument, "65536");
}

TEST(DepthConversion, RawRoundTripIsWithinHalfAUnit) {
  DepthConversion c;
  c.scale = 5000.0f;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> z(0.05f, 13.0f);
  for (int i = 0; i < 10000; ++i) {
    const float m = z(rng);
    const uint16_t raw = c.to_raw(m);
    ASSERT_NE(raw, 0);
    EXPECT_LE(std::abs(c.to_metres(raw) - m), 0.5f / c.scale + 1e-6f) << m;
  }
  const DepthImage img(2, 1, 1.25f);
  EXPECT_EQ(c.to_raw(img), RawDepthImage(2, 1, 6250));
  EXPECT_EQ(c.to_metres(c.to_raw(img)), img);
}

TEST(DepthConversion, InvalidDepthsBecomeZero) {
  DepthConversion c;
  c.scale = 5000.0f;
  for (float bad : {0.0f, -1.0f, std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(),
                    20.0f /* over 65535 / 5000 */, 0.00005f /* rounds to 0 */}) {
    EXPECT_EQ(c.to_raw(bad), 0) << bad;
  }
  c.scale = 1000.0f;
  c.invalid_values = {0, 65535};
  EXPECT_EQ(c.to_raw(65.535f), 0);  // would be the invalid marker
  c.max_depth = 3.0f;
  EXPECT_EQ(c.to_raw(3.5f), 0);
}

TEST(DepthConversion, ValidateRefusesBadParameters) {
  DepthConversion c;
  c.validate();
  c.scale = 0.0f;
  expect_error([&] { c.validate(); }, ErrorCode::kInvalidArgument, "scale");
  c.scale = 1000.0f;
  c.min_depth = 3.0f;
  c.max_depth = 2.0f;
  expect_error([&] { c.validate(); }, ErrorCode::kInvalidArgument, "range");
}

TEST(Frame, CountsValidDepth) {
  Frame f;
  f.depth = DepthImage(4, 2, 0.0f);
  f.depth(1, 1) = 1.5f;
  f.depth(3, 0) = 0.2f;
  EXPECT_EQ(f.valid_depth_count(), 2u);
  EXPECT_FALSE(f.has_color());
}

}  // namespace
}  // namespace slamcast::dataset
