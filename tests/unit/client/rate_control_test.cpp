#include <gtest/gtest.h>

#include "slamcast/client/rate_control.h"
#include "slamcast/core/error.h"

namespace slamcast::client {
namespace {

using Clock = RateController::Clock;

RateLimits limits() {
  RateLimits l;
  l.min_rate_hz = 5;
  l.max_rate_hz = 100;
  l.initial_rate_hz = 20;
  l.idle_rate_hz = 4;
  l.min_blocks = 64;
  l.max_blocks = 2048;
  l.initial_blocks = 256;
  l.max_in_flight = 2;
  return l;
}

TEST(RateController, GrowsSizeThenRateWhileMeshingKeepsUp) {
  RateController rc(limits());
  EXPECT_EQ(rc.blocks(), 256u);
  EXPECT_DOUBLE_EQ(rc.rate_hz(), 20);
  for (int i = 0; i < 200; ++i) rc.on_answer(rc.blocks(), 100000, 0);
  EXPECT_EQ(rc.blocks(), 2048u);
  EXPECT_DOUBLE_EQ(rc.rate_hz(), 100);
}

TEST(RateController, ShrinksWhenMeshingFallsBehindAndHoldsRequests) {
  RateController rc(limits());
  for (int i = 0; i < 200; ++i) rc.on_answer(rc.blocks(), 100000, 0);
  const auto now = Clock::now();
  EXPECT_TRUE(rc.may_send(now, 0, 0));
  EXPECT_FALSE(rc.may_send(now, 0, rc.high_water() + 1));  // backlog too large: wait
  rc.on_answer(2048, 100000, 10 * 2048);
  EXPECT_EQ(rc.blocks(), 1024u);
  EXPECT_DOUBLE_EQ(rc.rate_hz(), 50);
  for (int i = 0; i < 20; ++i) rc.on_answer(rc.blocks(), 100000, 1000000);
  EXPECT_EQ(rc.blocks(), 64u);
  EXPECT_DOUBLE_EQ(rc.rate_hz(), 5);
  // A backlog between one and two requests neither grows nor shrinks.
  rc.on_answer(64, 100000, 100);
  EXPECT_EQ(rc.blocks(), 64u);
}

TEST(RateController, KeepsToTheRateAndTheInFlightLimit) {
  RateController rc(limits());
  const auto t0 = Clock::now();
  ASSERT_TRUE(rc.may_send(t0, 0, 0));
  EXPECT_EQ(rc.on_sent(t0), 256u);
  EXPECT_FALSE(rc.may_send(t0 + std::chrono::milliseconds(49), 1, 0));
  EXPECT_TRUE(rc.may_send(t0 + std::chrono::milliseconds(50), 1, 0));
  EXPECT_FALSE(rc.may_send(t0 + std::chrono::milliseconds(50), 2, 0));
}

TEST(RateController, PollsSlowlyWhenNothingIsPending) {
  RateController rc(limits());
  rc.on_answer(10, 0, 0);
  EXPECT_TRUE(rc.idle());
  const auto t0 = Clock::now();
  rc.on_sent(t0);
  EXPECT_FALSE(rc.may_send(t0 + std::chrono::milliseconds(200), 0, 0));
  EXPECT_TRUE(rc.may_send(t0 + std::chrono::milliseconds(250), 0, 0));
  EXPECT_FALSE(rc.may_send(t0 + std::chrono::milliseconds(250), 1, 0));  // one poll at a time
  rc.on_answer(10, 5, 0);
  EXPECT_FALSE(rc.idle());
}

TEST(RateController, RespectsServerLimitsAndRefusals) {
  RateController rc(limits());
  rc.set_server_limits(512, 50);
  for (int i = 0; i < 200; ++i) rc.on_answer(rc.blocks(), 100000, 0);
  EXPECT_EQ(rc.blocks(), 512u);
  EXPECT_DOUBLE_EQ(rc.rate_hz(), 45);  // 90% of the server's limit
  rc.on_refused();
  EXPECT_EQ(rc.blocks(), 256u);
  EXPECT_DOUBLE_EQ(rc.rate_hz(), 22.5);
}

TEST(RateController, RejectsBadLimits) {
  RateLimits l = limits();
  l.min_rate_hz = 0;
  EXPECT_THROW(RateController{l}, Error);
  l = limits();
  l.min_blocks = 4096;
  EXPECT_THROW(RateController{l}, Error);
  l = limits();
  l.grow = 1.0;
  EXPECT_THROW(RateController{l}, Error);
}

}  // namespace
}  // namespace slamcast::client
