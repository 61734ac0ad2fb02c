#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <tuple>

#include "slamcast/dataset/association.h"
#include "test_util.h"

namespace slamcast::dataset {
namespace {

using Pairs = std::vector<std::pair<size_t, size_t>>;

Pairs pairs(const std::vector<TimestampMatch>& m) {
  Pairs p;
  for (const auto& x : m) p.emplace_back(x.first, x.second);
  return p;
}

// associate.py, literally: all candidates, sorted by (difference, a, b), greedy.
Pairs brute_force(const std::vector<double>& a, const std::vector<double>& b, double max_difference, double offset) {
  std::vector<std::tuple<double, double, double, size_t, size_t>> candidates;
  for (size_t i = 0; i < a.size(); ++i)
    for (size_t j = 0; j < b.size(); ++j) {
      const double d = std::abs(a[i] - (b[j] + offset));
      if (d < max_difference) candidates.emplace_back(d, a[i], b[j], i, j);
    }
  std::sort(candidates.begin(), candidates.end());
  std::vector<bool> ua(a.size()), ub(b.size());
  Pairs p;
  for (const auto& [d, ta, tb, i, j] : candidates) {
    if (ua[i] || ub[j]) continue;
    ua[i] = ub[j] = true;
    p.emplace_back(i, j);
  }
  std::sort(p.begin(), p.end(), [&](auto x, auto y) { return std::tie(a[x.first], x.first) < std::tie(a[y.first], y.first); });
  return p;
}

TEST(Association, PairsEqualTimestamps) {
  const std::vector<double> a{1.0, 2.0, 3.0}, b{1.0, 2.0, 3.0};
  EXPECT_EQ(pairs(associate_timestamps(a, b, 0.02)), (Pairs{{0, 0}, {1, 1}, {2, 2}}));
  EXPECT_TRUE(associate_timestamps({}, b, 0.02).empty());
  EXPECT_TRUE(associate_timestamps(a, {}, 0.02).empty());
}

TEST(Association, MaxDifferenceIsStrict) {
  const std::vector<double> a{0.0};
  EXPECT_TRUE(associate_timestamps(a, std::vector<double>{0.02}, 0.02).empty());
  const auto m = associate_timestamps(a, std::vector<double>{0.0199}, 0.02);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_NEAR(m[0].difference, 0.0199, 1e-12);
  EXPECT_TRUE(associate_timestamps(a, std::vector<double>{-0.03}, 0.02).empty());
}

TEST(Association, IsOneToOneAndGreedyByDifference) {
  // 0.015 is closest to 0.01 and takes it; 0.0 then has nothing left within 0.02.
  const std::vector<double> a{0.0, 0.015}, b{0.01, 0.03};
  EXPECT_EQ(pairs(associate_timestamps(a, b, 0.02)), (Pairs{{1, 0}}));
  // Two entries at the same time: the earlier index wins the tie, the other stays unmatched.
  EXPECT_EQ(pairs(associate_timestamps(std::vector<double>{1.0, 1.0}, std::vector<double>{1.0}, 0.02)),
            (Pairs{{0, 0}}));
  // Equal differences on both sides: the earlier first timestamp wins.
  EXPECT_EQ(pairs(associate_timestamps(std::vector<double>{0.75, 1.25}, std::vector<double>{1.0}, 0.5)),
            (Pairs{{0, 0}}));
}

TEST(Association, AppliesTheOffsetAndSortsByFirst) {
  EXPECT_EQ(pairs(associate_timestamps(std::vector<double>{1.0}, std::vector<double>{0.5}, 0.02, 0.5)),
            (Pairs{{0, 0}}));
  const std::vector<double> a{3.0, 1.0, 2.0}, b{2.001, 3.001, 0.999};
  EXPECT_EQ(pairs(associate_timestamps(a, b, 0.02)), (Pairs{{1, 2}, {2, 0}, {0, 1}}));
}

TEST(Association, MatchesAssociatePyOnRandomStreams) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> jitter(-0.02, 0.02);
  for (int trial = 0; trial < 5; ++trial) {
    std::vector<double> a, b;
    for (int i = 0; i < 800; ++i) a.push_back(i / 30.0 + jitter(rng));
    for (int i = 0; i < 700; ++i) b.push_back(i / 25.0 + jitter(rng));
    std::shuffle(b.begin(), b.end(), rng);
    const double offset = trial * 0.003;
    EXPECT_EQ(pairs(associate_timestamps(a, b, 0.015, offset)), brute_force(a, b, 0.015, offset)) << trial;
  }
}

TEST(Association, RefusesANegativeMaxDifference) {
  test::expect_error([] { associate_timestamps(std::vector<double>{1}, std::vector<double>{1}, -1); },
                     ErrorCode::kInvalidArgument, "max time difference");
  test::expect_error([] { associate_timestamps(std::vector<double>{1}, std::vector<double>{1}, std::nan("")); },
                     ErrorCode::kInvalidArgument, "max time difference");
}

}  // namespace
}  // namespace slamcast::dataset
