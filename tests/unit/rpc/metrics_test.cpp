#include <gtest/gtest.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/metrics.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

TEST(Metrics, NamingRulesAreEnforced) {
  Metrics metrics;
  EXPECT_NO_THROW(metrics.counter("slamcast_test_bytes_total", "bytes", {{"direction", "in"}}));
  EXPECT_NO_THROW(metrics.gauge("slamcast_test_active_streams", "streams"));
  EXPECT_NO_THROW(metrics.histogram("slamcast_test_latency_seconds", "latency", Metrics::latency_buckets()));
  EXPECT_NO_THROW(metrics.histogram("slamcast_test_batch_blocks", "blocks", Metrics::count_buckets()));
  EXPECT_THROW(metrics.counter("test_bytes_total", "no prefix"), Error);
  EXPECT_THROW(metrics.counter("slamcast_test_bytes", "counter without _total"), Error);
  EXPECT_THROW(metrics.gauge("slamcast_test_streams_total", "gauge with _total"), Error);
  EXPECT_THROW(metrics.histogram("slamcast_test_latency_ms", "not a base unit", Metrics::latency_buckets()), Error);
  EXPECT_THROW(metrics.counter("slamcast_Test_total", "upper case"), Error);
  EXPECT_THROW(metrics.counter("slamcast_test_total", "per-session label", {{"session_id", "abc"}}), Error);
  EXPECT_THROW(metrics.counter("slamcast_test_total", "per-client label", {{"client", "hmd"}}), Error);
  EXPECT_THROW(metrics.counter("slamcast_test_total", "bad label name", {{"Bad-Label", "x"}}), Error);
  // Same name, other type.
  EXPECT_THROW(metrics.gauge_family("slamcast_test_active_streams_total", "x"), Error);
  metrics.counter("slamcast_test_requests_total", "requests");
  EXPECT_THROW(metrics.histogram_family("slamcast_test_requests_total", "x"), Error);
  // Same family again is the same family.
  EXPECT_EQ(&metrics.counter_family("slamcast_test_bytes_total", "bytes"),
            &metrics.counter_family("slamcast_test_bytes_total", "bytes"));
}

TEST(Metrics, Buckets) {
  for (const auto& buckets : {Metrics::latency_buckets(), Metrics::size_buckets(), Metrics::count_buckets()}) {
    ASSERT_GT(buckets.size(), 5u);
    for (size_t i = 1; i < buckets.size(); ++i) EXPECT_LT(buckets[i - 1], buckets[i]);
  }
  EXPECT_LE(Metrics::latency_buckets().front(), 100e-6);
  EXPECT_GE(Metrics::latency_buckets().back(), 10.0);
  EXPECT_GE(Metrics::size_buckets().back(), 64.0 * 1024 * 1024);
}

TEST(Metrics, ScrapeOverHttpSeesCountersIncrease) {
  Metrics metrics;
  auto& bytes = metrics.counter("slamcast_test_relayed_bytes_total", "Bytes relayed", {{"direction", "upstream"}});
  auto& streams = metrics.gauge("slamcast_test_active_streams", "Open streams");
  auto& latency = metrics.histogram("slamcast_test_request_latency_seconds", "Request latency",
                                    Metrics::latency_buckets());
  testing::internal::CaptureStdout();
  MetricsExposer exposer("127.0.0.1:0", metrics.registry());
  const std::string announced = testing::internal::GetCapturedStdout();
  ASSERT_GT(exposer.port(), 0);
  EXPECT_EQ(announced, "metrics on 127.0.0.1:" + std::to_string(exposer.port()) + "\n");

  bytes.Increment(100);
  streams.Set(3);
  latency.Observe(0.002);
  const test::HttpResponse first = test::http_get("127.0.0.1", exposer.port(), "/metrics");
  ASSERT_EQ(first.status, 200);
  EXPECT_NE(first.body.find("# TYPE slamcast_test_relayed_bytes_total counter"), std::string::npos) << first.body;
  EXPECT_NE(first.body.find("# HELP slamcast_test_relayed_bytes_total Bytes relayed"), std::string::npos);
  EXPECT_EQ(test::prometheus_value(first.body, "slamcast_test_relayed_bytes_total", "direction=\"upstream\""), 100);
  EXPECT_EQ(test::prometheus_value(first.body, "slamcast_test_active_streams"), 3);
  EXPECT_EQ(test::prometheus_value(first.body, "slamcast_test_request_latency_seconds_count"), 1);
  EXPECT_EQ(test::prometheus_value(first.body, "slamcast_test_request_latency_seconds_bucket", "le=\"+Inf\""), 1);

  bytes.Increment(23);
  latency.Observe(0.5);
  const test::HttpResponse second = test::http_get("127.0.0.1", exposer.port(), "/metrics");
  ASSERT_EQ(second.status, 200);
  EXPECT_EQ(test::prometheus_value(second.body, "slamcast_test_relayed_bytes_total", "direction=\"upstream\""), 123);
  EXPECT_EQ(test::prometheus_value(second.body, "slamcast_test_request_latency_seconds_count"), 2);
  EXPECT_DOUBLE_EQ(*test::prometheus_value(second.body, "slamcast_test_request_latency_seconds_sum"), 0.502);

  EXPECT_EQ(test::http_get("127.0.0.1", exposer.port(), "/nothing-here").status, 404);
}

TEST(Metrics, ExposerErrors) {
  Metrics metrics;
  EXPECT_THROW(MetricsExposer("no-port", metrics.registry(), false), Error);
  MetricsExposer first("127.0.0.1:0", metrics.registry(), false);
  try {
    MetricsExposer second("127.0.0.1:" + std::to_string(first.port()), metrics.registry(), false);
    FAIL() << "bound a busy port";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnavailable);
  }
}

}  // namespace
}  // namespace slamcast::rpc
