#pragma once
// Pairing of two timestamp lists (colour/depth/ground truth), as TUM's
// associate.py does it.

#include <cstddef>
#include <span>
#include <vector>

namespace slamcast::dataset {

struct TimestampMatch {
  size_t first = 0;   // index into the first list
  size_t second = 0;  // index into the second list
  double difference = 0.0;  // |first - (second + offset)|, seconds
};

// One-to-one matches between `first` and `second` (in any order): every pair with
// |a - (b + offset)| < max_difference is a candidate, and candidates are taken
// greedily by increasing difference (ties: earlier a, then earlier b) while both
// entries are still free. Returned in increasing order of the first timestamps.
// Throws kInvalidArgument for a negative or NaN max_difference.
std::vector<TimestampMatch> associate_timestamps(std::span<const double> first, std::span<const double> second,
                                                 double max_difference, double offset = 0.0);

}  // namespace slamcast::dataset
