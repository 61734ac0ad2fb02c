#include "slamcast/bench/measure.h"

#include <sys/resource.h>

#include <ctime>

namespace slamcast::bench {

double thread_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

double process_cpu_seconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
}

double sorted_quantile(std::span<const double> sorted, double q) {
  if (sorted.empty()) return 0;
  const auto at = static_cast<size_t>(std::max(0.0, q) * static_cast<double>(sorted.size()));
  return sorted[std::min(sorted.size() - 1, at)];
}

double median(std::vector<double> values) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  const size_t half = values.size() / 2;
  return values.size() % 2 != 0 ? values[half] : 0.5 * (values[half - 1] + values[half]);
}

LatencySummary summarize_latencies(std::vector<double> seconds) {
  std::sort(seconds.begin(), seconds.end());
  LatencySummary s;
  s.count = seconds.size();
  s.p50 = sorted_quantile(seconds, 0.50);
  s.p99 = sorted_quantile(seconds, 0.99);
  s.max = seconds.empty() ? 0 : seconds.back();
  return s;
}

}  // namespace slamcast::bench
