#pragma once
// What the benchmarks measure with: CPU clocks, best-of-rounds timing of a piece of work, and
// latency quantiles and medians.

#include <algorithm>
#include <cstddef>
#include <span>
#include <vector>

namespace slamcast::bench {

// User + system CPU seconds of the calling thread: per-core throughput that other load on the
// machine skews less than wall time does.
double thread_cpu_seconds();
// User + system CPU seconds of this whole process so far.
double process_cpu_seconds();

// Seconds per run of fn: the best of five rounds of at least min_seconds / 5 of thread CPU time
// each, after one warm-up run, so that other load on the machine (caches, shared cores) skews it
// less.
template <class F>
double time_per_run(F&& fn, double min_seconds = 0.5) {
  fn();
  double best = 1e30;
  for (int round = 0; round < 5; ++round) {
    int runs = 0;
    const double start = thread_cpu_seconds();
    do {
      fn();
      ++runs;
    } while (thread_cpu_seconds() - start < min_seconds / 5);
    best = std::min(best, (thread_cpu_seconds() - start) / runs);
  }
  return best;
}

// Thread CPU seconds of one run of fn, the best of five rounds; setup runs before each round,
// untimed (for work that consumes its input, e.g. filling a fresh store).
template <class Setup, class F>
double best_of_five(Setup&& setup, F&& fn) {
  double best = 1e30;
  for (int round = 0; round < 5; ++round) {
    setup();
    const double start = thread_cpu_seconds();
    fn();
    best = std::min(best, thread_cpu_seconds() - start);
  }
  return best;
}

// The value at quantile q in [0, 1] of ascending values: element min(n - 1, floor(q * n)), so
// that q = 0.99 of 100 values is the largest; 0 when there are none.
double sorted_quantile(std::span<const double> sorted, double q);

// The middle value (the mean of the middle two for an even count); 0 when there are none.
double median(std::vector<double> values);

// Request latencies in seconds, summarised.
struct LatencySummary {
  size_t count = 0;
  double p50 = 0;
  double p99 = 0;
  double max = 0;
};
LatencySummary summarize_latencies(std::vector<double> seconds);

}  // namespace slamcast::bench
