#include "slamcast/dataset/association.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>
#include <tuple>

#include "slamcast/core/error.h"

namespace slamcast::dataset {

std::vector<TimestampMatch> associate_timestamps(std::span<const double> first, std::span<const double> second,
                                                 double max_difference, double offset) {
  if (!(max_difference >= 0.0)) {
    throw_error(ErrorCode::kInvalidArgument, "max time difference must be >= 0, got " + std::to_string(max_difference));
  }
  // Candidates come from a sliding window over the sorted second list, so the
  // cost is O((n + m) log(n + m) + candidates), not associate.py's O(n * m).
  std::vector<size_t> order(second.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return second[a] < second[b]; });

  struct Candidate {
    double difference;
    double a, b;
    size_t i, j;
  };
  std::vector<Candidate> candidates;
  for (size_t i = 0; i < first.size(); ++i) {
    const double target = first[i] - offset;  // b must lie within max_difference of it
    auto it = std::lower_bound(order.begin(), order.end(), target - max_difference,
                               [&](size_t j, double value) { return second[j] < value; });
    for (; it != order.end() && second[*it] <= target + max_difference; ++it) {
      const double d = std::abs(first[i] - (second[*it] + offset));
      if (d < max_difference) candidates.push_back({d, first[i], second[*it], i, *it});
    }
  }
  std::sort(candidates.begin(), candidates.end(), [](const Candidate& x, const Candidate& y) {
    return std::tie(x.difference, x.a, x.b, x.i, x.j) < std::tie(y.difference, y.a, y.b, y.i, y.j);
  });

  std::vector<char> used_first(first.size(), 0), used_second(second.size(), 0);
  std::vector<TimestampMatch> matches;
  for (const Candidate& c : candidates) {
    if (used_first[c.i] || used_second[c.j]) continue;
    used_first[c.i] = used_second[c.j] = 1;
    matches.push_back({c.i, c.j, c.difference});
  }
  std::sort(matches.begin(), matches.end(), [&](const TimestampMatch& x, const TimestampMatch& y) {
    return std::tie(first[x.first], x.first) < std::tie(first[y.first], y.first);
  });
  return matches;
}

}  // namespace slamcast::dataset
