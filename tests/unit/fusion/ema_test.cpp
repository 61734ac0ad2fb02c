// The stream-set EMA (paper equations 1-2) and the prefetch rule against values
// computed by hand.

#include <gtest/gtest.h>

#include <cmath>

#include "fusion_test_util.h"
#include "slamcast/fusion/stream_ema.h"

namespace slamcast::fusion {
namespace {

TEST(StreamSetEma, StartsAtTheFirstSample) {
  StreamSetEma ema(5.0);
  EXPECT_TRUE(ema.empty());
  EXPECT_DOUBLE_EQ(ema.add(10.0, 40.0), 40.0);
  EXPECT_FALSE(ema.empty());
}

TEST(StreamSetEma, FollowsTheLinearInterpolationOperator) {
  StreamSetEma ema(5.0);
  ema.add(0.0, 100.0);
  // t = 5: a = 1, u = e^-1 = 0.367879441171, v = 1 - e^-1 = 0.632120558829.
  // EMA = u*100 + (v - u)*100 + (1 - v)*200 = 36.7879 + 26.4241 + 73.5759 = 136.787944117.
  EXPECT_NEAR(ema.add(5.0, 200.0), 136.787944117, 1e-8);
  // t = 7.5: a = 0.5, u = 0.606530659713, v = (1 - u)/0.5 = 0.786938680575.
  // EMA = u*136.787944117 + (v - u)*200 + (1 - v)*0 = 82.9661 + 36.0816 = 119.047686159.
  EXPECT_NEAR(ema.add(7.5, 0.0), 119.047686159, 1e-8);
  EXPECT_NEAR(ema.value(), 119.047686159, 1e-8);
}

TEST(StreamSetEma, AConstantSeriesStaysConstant) {
  StreamSetEma ema(5.0);
  for (int i = 0; i < 100; ++i) EXPECT_NEAR(ema.add(i * 0.033, 512.0), 512.0, 1e-9);
}

TEST(StreamSetEma, TinyStepsAreExact) {
  // a = 1e-12: 1 - v = a/2: EMA = 0.5e-12 * 1000 = 5e-10 (1 - v computed as 1 - v
  // would lose most of its digits).
  StreamSetEma ema(5.0);
  ema.add(0.0, 0.0);
  EXPECT_NEAR(ema.add(5e-12, 1000.0), 5e-10, 1e-20);
}

TEST(StreamSetEma, SamplesWithoutTimeProgressKeepTheAverage) {
  StreamSetEma ema(5.0);
  ema.add(1.0, 10.0);
  EXPECT_DOUBLE_EQ(ema.add(1.0, 500.0), 10.0);  // same time: EMA unchanged, sample replaced
  EXPECT_DOUBLE_EQ(ema.add(0.5, 700.0), 10.0);  // earlier time: the same
  // Next step interpolates from the replaced sample (700) at t = 1:
  // u*10 + (v - u)*700 + (1 - v)*0 = 3.6788 + 184.9688 = 188.647576772.
  EXPECT_NEAR(ema.add(6.0, 0.0), 188.647576772, 1e-8);
}

TEST(StreamSetEma, RejectsBadTau) {
  test::expect_error([] { StreamSetEma ema(0.0); }, ErrorCode::kInvalidArgument, "tau");
  test::expect_error([] { StreamSetEma ema(-1.0); }, ErrorCode::kInvalidArgument, "tau");
}

TEST(PrefetchRule, FiresBelowTheThresholdAtMostEveryInterval) {
  PrefetchRule rule(100.0, 5.0, 5.0);
  // The session start counts as a prefetch: nothing before t = 5.
  EXPECT_FALSE(rule.update(0.0, 0.0));
  EXPECT_FALSE(rule.update(2.0, 0.0));
  EXPECT_FALSE(rule.update(4.999, 0.0));
  EXPECT_TRUE(rule.update(5.0, 0.0));
  EXPECT_EQ(*rule.last_prefetch(), 5.0);
  EXPECT_FALSE(rule.update(9.0, 0.0));
  EXPECT_TRUE(rule.update(10.0, 0.0));
}

TEST(PrefetchRule, WaitsWhileTheAverageIsHigh) {
  PrefetchRule rule(100.0, 5.0, 5.0);
  rule.update(0.0, 1000.0);
  EXPECT_FALSE(rule.update(5.0, 1000.0));  // EMA 1000
  // The set drains to 0 at t = 6: EMA(6) = u*1000 + (v-u)*1000 + (1-v)*0 = v*1000 = 906.346 (a = 0.2).
  const double u6 = std::exp(-0.2), v6 = (1 - u6) / 0.2;
  const double ema6 = u6 * 1000.0 + (v6 - u6) * 1000.0;
  EXPECT_FALSE(rule.update(6.0, 0.0));
  EXPECT_NEAR(rule.ema(), ema6, 1e-9);
  // Each second of an empty set multiplies the EMA by e^-0.2 after the first
  // step: below 100 first at t = 6 + n with ema6 * e^(-0.2 n) < 100.
  double ema = ema6;
  double t = 6.0;
  while (ema >= 100.0) {
    t += 1.0;
    ema *= std::exp(-0.2);
    const bool fired = rule.update(t, 0.0);
    EXPECT_NEAR(rule.ema(), ema, 1e-9);
    EXPECT_EQ(fired, ema < 100.0) << "t = " << t;
  }
  // 906.346 e^(-0.2 n) < 100 first for n = 12 (EMA 100.43 at t = 17, 82.22 at t = 18).
  EXPECT_EQ(t, 18.0);
}

TEST(PrefetchRule, RejectsANegativeInterval) {
  test::expect_error([] { PrefetchRule r(1.0, -1.0); }, ErrorCode::kInvalidArgument, "interval");
}

}  // namespace
}  // namespace slamcast::fusion
