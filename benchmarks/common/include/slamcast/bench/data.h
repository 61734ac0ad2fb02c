#pragma once
// Where the benchmarks find the test data (see /work/shared/data/README.md).

#include <filesystem>

namespace slamcast::bench {

// $SLAMCAST_DATA_DIR when set and not empty, else ../shared/data beside the source tree.
std::filesystem::path data_dir();

// data_dir()/7scenes-300; empty when it does not exist.
std::filesystem::path seven_scenes_dir();

}  // namespace slamcast::bench
