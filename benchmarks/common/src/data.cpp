#include "slamcast/bench/data.h"

#include <cstdlib>

namespace slamcast::bench {

std::filesystem::path data_dir() {
  if (const char* env = std::getenv("SLAMCAST_DATA_DIR"); env != nullptr && *env != '\0') return env;
  return std::filesystem::path(SLAMCAST_SOURCE_DIR) / ".." / "shared" / "data";
}

std::filesystem::path seven_scenes_dir() {
  const std::filesystem::path dir = data_dir() / "7scenes-300";
  return std::filesystem::is_directory(dir) ? dir : std::filesystem::path();
}

}  // namespace slamcast::bench
