#pragma once
// The model server's serving pattern reduced to its transport: a backend whose Explore service
// answers a hello with a Welcome and every BlockRequest with one McBlockBatch carrying the same
// cached payload (compress-once), and viewers, each on its own connection, that request batches
// at a fixed rate or with a window in flight. rpc_stream_bench runs both in one process;
// gateway_relay_bench puts slamcast-gateway between them.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "slamcast/bench/measure.h"

namespace CLI {
class App;
}

namespace slamcast::bench {

// A gRPC server on 127.0.0.1, on a free port, serving the batch backend.
class BatchServer {
 public:
  // announce: print "listening on HOST:PORT" once serving (what ListeningProcess waits for).
  BatchServer(size_t payload_bytes, bool announce);
  ~BatchServer();
  BatchServer(const BatchServer&) = delete;
  BatchServer& operator=(const BatchServer&) = delete;

  const std::string& address() const;
  // Serves until SIGTERM or SIGINT.
  void run_until_signal();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct BatchLoad {
  double rate_hz = 100;  // requests per second and viewer; <= 0: as fast as answers come
  int window = 4;        // requests in flight per viewer when rate_hz <= 0
  double seconds = 3;    // measured time

  // "100 Hz per viewer" or "saturating, window 4".
  std::string describe() const;
};

struct BatchLoadResult {
  double seconds = 0;          // the measured time
  uint64_t answered = 0;       // batches received for the requests sent in it
  uint64_t payload_bytes = 0;  // their payloads
  LatencySummary latency;      // request sent -> batch received
  double requests_per_second() const { return seconds > 0 ? static_cast<double>(answered) / seconds : 0; }
  double payload_mb_per_second() const { return seconds > 0 ? static_cast<double>(payload_bytes) / seconds / 1e6 : 0; }
};

// --viewers (comma-separated counts), --rate, --window, --payload-bytes and --seconds, defaulting
// to the values they hold now.
void add_batch_load_options(CLI::App& app, std::vector<int>& viewer_counts, BatchLoad& load, int& payload_bytes);

// Viewers on one target, each with an Explore call of its own on a connection of its own (as
// real clients have), past their hello and one warm-up round trip.
class BatchViewers {
 public:
  // bearer_token: sent on every call when not empty. Error(kUnavailable) when a call ends before
  // its warm-up answer.
  BatchViewers(const std::string& target, int count, const std::string& bearer_token = {});
  // Cancels the calls and waits for them to end.
  ~BatchViewers();
  BatchViewers(const BatchViewers&) = delete;
  BatchViewers& operator=(const BatchViewers&) = delete;

  // Runs one load, then gives the answers still in flight 300 ms to arrive (they count for the
  // latencies): CPU time measured around run() covers both.
  BatchLoadResult run(const BatchLoad& load);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace slamcast::bench
