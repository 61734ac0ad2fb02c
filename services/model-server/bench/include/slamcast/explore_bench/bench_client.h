#pragma once
// The paper's benchmark client: viewers that request blocks at a fixed rate and discard what
// they receive (batches are counted, never decoded), measuring request latency, blocks and
// bytes. benchmarks/server runs it against slamcast-model-server; the explore CLI's
// `--bench RATE,SIZE` mode is meant to be a thin front end to run_bench().
//
// Each viewer is one Explore call (by default on its own connection). A scheduler thread sends
// every viewer a BlockRequest per period, viewers spread evenly over the period; a viewer that
// still waits for max_in_flight answers skips the tick (counted as missed), so an overloaded
// server shows up as missed ticks and latency, not as an ever-growing backlog. Each request
// acknowledges the last batch received, as a real client does.

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "slamcast/rpc/client.h"
#include "slamcast/v1/explore.pb.h"

namespace slamcast::explore_bench {

struct BenchOptions {
  rpc::ChannelOptions channel;  // target, TLS, bearer token
  std::string scene;
  size_t viewers = 1;
  double rate_hz = 100;        // requests per second and viewer
  uint32_t max_blocks = 512;   // per request
  v1::RequestStrategy strategy = v1::REQUEST_STRATEGY_GENERATION_ORDER;
  v1::BlockCodec codec = v1::BLOCK_CODEC_UNSPECIFIED;
  size_t max_in_flight = 2;    // answers a viewer may wait for before it skips a tick
  bool own_connections = true;  // one HTTP/2 connection per viewer (false: one shared)
  // Stop once every viewer got a batch with nothing pending after it (its model is in sync:
  // the "join" phase), or after `duration`, whichever comes first.
  bool until_synced = false;
  std::chrono::milliseconds duration{std::chrono::seconds(10)};
  // Requests answered in this first part of the run are not counted.
  std::chrono::milliseconds warmup{0};
};

struct BenchResult {
  size_t viewers = 0;       // connected (welcomed)
  double seconds = 0;       // measured time (after the warmup)
  uint64_t requests = 0;    // sent in the measured time
  uint64_t answered = 0;    // batches received in it
  uint64_t errors = 0;      // Error answers and calls that ended early
  uint64_t missed_ticks = 0;
  uint64_t blocks = 0;      // blocks received
  uint64_t removals = 0;
  uint64_t bytes = 0;       // serialized response bytes
  uint64_t empty_batches = 0;
  bool synced = false;      // every viewer got a batch with nothing pending after it
  std::vector<double> latencies;  // seconds, request sent -> batch received

  // Latency quantile q in [0, 1] (0 when nothing was answered).
  double latency(double q) const;
  double blocks_per_second() const { return seconds > 0 ? static_cast<double>(blocks) / seconds : 0; }
  double bytes_per_second() const { return seconds > 0 ? static_cast<double>(bytes) / seconds : 0; }
};

// A set of connected viewers (fresh sessions) that can run several loads one after another,
// e.g. a join phase and then a steady phase on the same sessions.
class BenchViewers {
 public:
  // Connects options.viewers viewers to options.scene (channel, codec, own_connections);
  // Error(kUnavailable) when none is welcomed within 30 s.
  explicit BenchViewers(const BenchOptions& options);
  // Half-closes the calls and waits for them to end.
  ~BenchViewers();
  BenchViewers(const BenchViewers&) = delete;
  BenchViewers& operator=(const BenchViewers&) = delete;

  size_t connected() const;
  // Runs one load (rate, request size, strategy, in-flight limit, duration, warmup, until_synced).
  BenchResult run(const BenchOptions& load);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Connects, runs one load, disconnects.
BenchResult run_bench(const BenchOptions& options);

}  // namespace slamcast::explore_bench
