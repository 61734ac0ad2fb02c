#pragma once
// Helpers of the dataset tests: temporary folders, small files, the test data.

#include <gtest/gtest.h>
#include <stdlib.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "slamcast/core/error.h"
#include "slamcast/testing/expect_error.h"

namespace slamcast::dataset::test {

// A fresh folder under the system temp directory, removed with its contents.
class TempDir {
 public:
  TempDir() {
    std::string pattern = (std::filesystem::temp_directory_path() / "slamcast-dataset-XXXXXX").string();
    if (!mkdtemp(pattern.data())) throw std::runtime_error("mkdtemp failed");
    path_ = pattern;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

inline void write_file(const std::filesystem::path& file, const std::string& content) {
  std::filesystem::create_directories(file.parent_path());
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  out << content;
}

// Test data (CI has it): $SLAMCAST_DATA_DIR, else ../shared/data beside the checkout.
inline std::filesystem::path data_dir() {
  if (const char* env = std::getenv("SLAMCAST_DATA_DIR"); env && *env) return env;
  return std::filesystem::path(SLAMCAST_SOURCE_DIR) / ".." / "shared" / "data";
}

using slamcast::test_support::expect_error;

}  // namespace slamcast::dataset::test
