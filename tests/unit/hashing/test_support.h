#pragma once
// Shared by the hashing tests: the backends and layouts every test body runs
// on, test sizes, key generators.

#include <gtest/gtest.h>

#include <cstdint>
#include <cstdlib>
#include <random>
#include <string>
#include <unordered_set>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/device.h"
#include "slamcast/hashing/hash_map.h"
#include "slamcast/hashing/hash_set.h"

namespace slamcast::hashing::testing {

struct Param {
  Backend backend;
  Layout layout;
  Insertion insertion = Insertion::kLockFree;  // kBuckets only
};

inline std::string param_name(const ::testing::TestParamInfo<Param>& info) {
  std::string name = std::string(to_string(info.param.backend)) + "_" + std::string(to_string(info.param.layout));
  if (info.param.layout == Layout::kBuckets && info.param.insertion == Insertion::kLocked) name += "_locked";
  return name;
}

// hashing_tests runs every body on the CPU backend; hashing_gpu_tests on the
// CUDA backend (with CPU tables as the oracle where results are deterministic);
// both on the bucket layout with each insertion mode, and on the paper layout.
inline std::vector<Param> params() {
#if SLAMCAST_TEST_CUDA
  const Backend b = Backend::kCuda;
#else
  const Backend b = Backend::kCpu;
#endif
  return {{b, Layout::kBuckets, Insertion::kLockFree}, {b, Layout::kBuckets, Insertion::kLocked}, {b, Layout::kPaper}};
}

// SLAMCAST_TEST_SCALE=small (ThreadSanitizer, compute-sanitizer) asks for less work.
inline bool small_scale() {
  const char* s = std::getenv("SLAMCAST_TEST_SCALE");
  return s && std::string(s) == "small";
}
inline size_t scaled(size_t normal, size_t small) { return small_scale() ? small : normal; }

inline bool on_gpu(const Param& p) { return p.backend == Backend::kCuda; }

inline TableOptions options_for(const Param& p, size_t capacity, bool grow = true) {
  TableOptions o;
  o.backend = p.backend;
  o.layout = p.layout;
  o.insertion = p.insertion;
  o.capacity = capacity;
  o.grow = grow;
  return o;
}

// Distinct random valid keys.
inline std::vector<uint64_t> distinct_keys(size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<uint64_t> keys;
  keys.reserve(n);
  std::unordered_set<uint64_t> seen;
  while (keys.size() < n) {
    const uint64_t k = rng() >> 1;
    if (seen.insert(k).second) keys.push_back(k);
  }
  return keys;
}

// Keys that share one home bucket in a table of the given options (growth off).
inline std::vector<uint64_t> colliding_keys(const TableOptions& options, size_t n, uint64_t seed) {
  TableOptions o = options;
  o.backend = Backend::kCpu;
  const HashSet<uint64_t> probe(o);
  std::mt19937_64 rng(seed);
  const uint64_t target = probe.bucket_of(rng() >> 1);
  std::vector<uint64_t> keys;
  while (keys.size() < n) {
    const uint64_t k = rng() >> 1;
    if (probe.bucket_of(k) == target) keys.push_back(k);
  }
  return keys;
}

// Voxel-block-like keys: a walk through space, each step touching the blocks
// around the camera, so most keys repeat.
inline std::vector<BlockKey> voxel_keys(size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<BlockKey> keys;
  keys.reserve(n);
  int x = 0, y = 0, z = 0;
  while (keys.size() < n) {
    x += static_cast<int>(rng() % 3) - 1;
    y += static_cast<int>(rng() % 3) - 1;
    z += static_cast<int>(rng() % 3) - 1;
    for (int i = 0; i < 64 && keys.size() < n; ++i) {
      keys.emplace_back(x + static_cast<int>(rng() % 9) - 4, y + static_cast<int>(rng() % 9) - 4,
                        z + static_cast<int>(rng() % 5) - 2);
    }
  }
  return keys;
}

#define EXPECT_VALID(table)                                   \
  do {                                                        \
    const ::slamcast::hashing::ValidationReport r_ = (table).validate(); \
    EXPECT_TRUE(r_.ok) << r_.message;                         \
  } while (0)

}  // namespace slamcast::hashing::testing
