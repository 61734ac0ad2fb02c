#include "slamcast/core/block_key.h"

#include <gtest/gtest.h>

#include <random>
#include <unordered_set>

#include "slamcast/core/hash.h"

namespace slamcast {
namespace {

TEST(BlockKey, RoundTripsEveryCornerOfTheRange) {
  const int32_t values[] = {BlockKey::kMinCoord, BlockKey::kMinCoord + 1, -2, -1, 0, 1, 2, BlockKey::kMaxCoord - 1,
                            BlockKey::kMaxCoord};
  for (int32_t x : values)
    for (int32_t y : values)
      for (int32_t z : values) {
        const BlockKey k(x, y, z);
        ASSERT_TRUE(k.valid());
        EXPECT_EQ(k.x(), x);
        EXPECT_EQ(k.y(), y);
        EXPECT_EQ(k.z(), z);
        EXPECT_EQ(BlockKey(k.coord()), k);
      }
}

TEST(BlockKey, DistinctCoordinatesGiveDistinctKeys) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<int32_t> d(BlockKey::kMinCoord, BlockKey::kMaxCoord);
  std::unordered_set<uint64_t> seen;
  std::unordered_set<uint64_t> coords;
  for (int i = 0; i < 100000; ++i) {
    const int32_t x = d(rng), y = d(rng), z = d(rng);
    const BlockKey k(x, y, z);
    EXPECT_EQ(k.x(), x);
    EXPECT_EQ(k.y(), y);
    EXPECT_EQ(k.z(), z);
    seen.insert(k.packed());
  }
  EXPECT_GT(seen.size(), 99990u);
}

TEST(BlockKey, InvalidIsNotAValidKey) {
  EXPECT_FALSE(BlockKey::invalid().valid());
  EXPECT_TRUE(BlockKey(0, 0, 0).valid());
  EXPECT_FALSE(BlockKey::in_range(BlockKey::kMaxCoord + 1, 0, 0));
  EXPECT_TRUE(BlockKey::in_range(BlockKey::kMinCoord, BlockKey::kMaxCoord, 0));
}

TEST(SpatialHash, MatchesThePaperFormula) {
  const BlockKey k(3, -5, 7);
  const uint32_t expected = (3u * 73856093u) ^ (static_cast<uint32_t>(-5) * 19349669u) ^ (7u * 83492791u);
  EXPECT_EQ(SpatialHash{}(k), expected);
}

TEST(MixHash, SpreadsNeighbouringKeysOverBuckets) {
  // 16^3 neighbouring blocks over 4096 buckets: a good mixer fills most of them.
  std::unordered_set<uint64_t> buckets;
  for (int x = 0; x < 16; ++x)
    for (int y = 0; y < 16; ++y)
      for (int z = 0; z < 16; ++z) buckets.insert(MixHash{}(BlockKey(x, y, z)) & 4095);
  EXPECT_GT(buckets.size(), 2400u);  // ~63% expected for a random function
}

}  // namespace
}  // namespace slamcast
