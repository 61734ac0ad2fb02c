// Kernels that use the device view directly, as fusion's allocation kernels
// will: mixed operations of many GPU threads at once, checked against the CPU.

#include <gtest/gtest.h>

#include <cuda_runtime.h>

#include <unordered_map>
#include <unordered_set>

#include "slamcast/core/cuda/buffer.cuh"
#include "slamcast/hashing/hash_map.h"
#include "slamcast/hashing/hash_set.h"
#include "slamcast/hashing/view.h"
#include "test_support.h"

namespace slamcast::hashing::testing {
namespace {

// Thread i: insert (op 0), erase (op 1) or look up (op 2) key[i].
__global__ void mixed_set_ops(SetView<uint64_t> view, const uint64_t* keys, const int* ops, size_t n, Status* out) {
  const size_t i = blockIdx.x * static_cast<size_t>(blockDim.x) + threadIdx.x;
  if (i >= n) return;
  if (ops[i] == 0) {
    out[i] = view.insert(keys[i]);
  } else if (ops[i] == 1) {
    out[i] = view.erase(keys[i]);
  } else {
    out[i] = view.contains(keys[i]) ? Status::kFound : Status::kNotFound;
  }
}

// Allocation as fusion does it: many threads ask for the same blocks; the
// block index comes from a counter, drawn only by the thread that inserts.
template <class View>
__global__ void allocate_blocks(View view, const BlockKey* keys, size_t n, uint32_t* next, uint32_t* ids,
                                Status* out) {
  const size_t i = blockIdx.x * static_cast<size_t>(blockDim.x) + threadIdx.x;
  if (i >= n) return;
  uint32_t id = 0;
  out[i] = view.find_or_insert(keys[i], [&] { return atomicAdd(next, 1u); }, &id);
  ids[i] = id;
}

// One thread inserts and erases one key over and over through the view; out[0]
// receives the number of cycles before the first kFull (or `cycles`).
__global__ void churn_one_key(SetView<uint64_t> view, uint64_t key, uint32_t cycles, uint32_t* out) {
  uint32_t c = 0;
  for (; c < cycles; ++c) {
    if (view.insert(key) != Status::kInserted) break;
    if (view.erase(key) != Status::kErased) break;
  }
  out[0] = c;
}

// Thread i: the unchanging lookup of keys[i] (value, or ~0 when absent).
__global__ void unchanging_lookups(MapView<uint64_t, uint32_t> view, const uint64_t* keys, size_t n, uint32_t* out) {
  const size_t i = blockIdx.x * static_cast<size_t>(blockDim.x) + threadIdx.x;
  if (i >= n) return;
  uint32_t v = 0;
  out[i] = view.find_unchanging(keys[i], &v) ? v : ~0u;
}

class DeviceViewTest : public ::testing::TestWithParam<Insertion> {};

TEST_P(DeviceViewTest, MixedKernelOpsMatchTheOracle) {
  const size_t n = scaled(1 << 20, 1 << 12);
  HashSet<uint64_t> set(TableOptions{.capacity = 2 * n, .backend = Backend::kCuda, .insertion = GetParam()});
  // First half of the keys stored; each key gets one op, so results are exact.
  const std::vector<uint64_t> keys = distinct_keys(n, 99);
  set.insert(std::span<const uint64_t>(keys.data(), n / 2));
  std::vector<int> ops(n);
  for (size_t i = 0; i < n; ++i) ops[i] = static_cast<int>((keys[i] >> 7) % 3);
  cuda::DeviceBuffer<uint64_t> d_keys;
  d_keys.upload(keys);
  cuda::DeviceBuffer<int> d_ops;
  d_ops.upload(ops);
  cuda::DeviceBuffer<Status> d_out(n);
  mixed_set_ops<<<cuda::grid_for(n, 256), 256>>>(set.view(), d_keys.data(), d_ops.data(), n, d_out.data());
  SLAMCAST_CUDA_CHECK_LAUNCH();
  const std::vector<Status> out = d_out.to_host();
  size_t expected_size = n / 2;
  for (size_t i = 0; i < n; ++i) {
    const bool present = i < n / 2;
    const Status want = ops[i] == 0   ? (present ? Status::kPresent : Status::kInserted)
                        : ops[i] == 1 ? (present ? Status::kErased : Status::kNotFound)
                                      : (present ? Status::kFound : Status::kNotFound);
    ASSERT_EQ(out[i], want) << i;
    if (ops[i] == 0 && !present) ++expected_size;
    if (ops[i] == 1 && present) --expected_size;
  }
  EXPECT_EQ(set.size(), expected_size);
  EXPECT_VALID(set);
}

TEST_P(DeviceViewTest, SameKeysFromManyThreadsAllocateOnce) {
  const std::vector<BlockKey> keys = voxel_keys(scaled(1 << 20, 1 << 13), 5);
  for (Layout layout : {Layout::kBuckets, Layout::kPaper}) {
    HashMap<BlockKey, uint32_t> map(
        TableOptions{.capacity = 1 << 18, .backend = Backend::kCuda, .layout = layout, .insertion = GetParam()});
    cuda::DeviceBuffer<BlockKey> d_keys;
    d_keys.upload(keys);
    cuda::DeviceBuffer<uint32_t> next(1), ids(keys.size());
    next.fill_zero();
    cuda::DeviceBuffer<Status> out(keys.size());
    const unsigned grid = cuda::grid_for(keys.size(), 256);
    if (layout == Layout::kBuckets) {
      allocate_blocks<<<grid, 256>>>(map.view(), d_keys.data(), keys.size(), next.data(), ids.data(), out.data());
    } else {
      allocate_blocks<<<grid, 256>>>(map.view<Layout::kPaper>(), d_keys.data(), keys.size(), next.data(), ids.data(),
                                     out.data());
    }
    SLAMCAST_CUDA_CHECK_LAUNCH();
    const std::vector<uint32_t> id = ids.to_host();
    const std::vector<Status> status = out.to_host();
    const std::unordered_set<BlockKey> distinct(keys.begin(), keys.end());
    // Exactly one inserting thread per distinct key, every thread sees that key's id.
    std::unordered_map<BlockKey, uint32_t> id_of;
    size_t inserted = 0;
    for (size_t i = 0; i < keys.size(); ++i) {
      ASSERT_TRUE(status[i] == Status::kInserted || status[i] == Status::kPresent) << to_string(status[i]);
      inserted += status[i] == Status::kInserted;
      const auto it = id_of.emplace(keys[i], id[i]).first;
      ASSERT_EQ(it->second, id[i]) << "two ids for one block";
    }
    EXPECT_EQ(inserted, distinct.size());
    EXPECT_EQ(next.to_host()[0], distinct.size());
    EXPECT_EQ(map.size(), distinct.size());
    const FindResult<uint32_t> found = map.find(std::vector<BlockKey>(distinct.begin(), distinct.end()));
    for (size_t i = 0; i < found.status.size(); ++i) ASSERT_EQ(found.status[i], Status::kFound);
    EXPECT_VALID(map);
  }
}

// A view never rebuilds: lock-free churn of one key runs out of empty slots on
// its probe sequence (kFull) until the host reclaims them; locked churn reuses.
TEST_P(DeviceViewTest, ChurnReportsFullUntilReclaimed) {
  HashSet<uint64_t> set(TableOptions{.capacity = 4096, .backend = Backend::kCuda, .insertion = GetParam()});
  cuda::DeviceBuffer<uint32_t> out(1);
  churn_one_key<<<1, 1>>>(set.view(), 12345, 2000, out.data());
  SLAMCAST_CUDA_CHECK_LAUNCH();
  const uint32_t cycles = out.to_host()[0];
  EXPECT_EQ(set.size(), 0u);
  EXPECT_VALID(set);
  if (GetParam() == Insertion::kLocked) {
    EXPECT_EQ(cycles, 2000u);
    return;
  }
  EXPECT_LE(cycles, 4u * 128u);
  EXPECT_EQ(set.insert_one(12345), Status::kInserted) << "a host insertion reclaims by itself";
  EXPECT_EQ(set.erase_one(12345), Status::kErased);
  churn_one_key<<<1, 1>>>(set.view(), 12345, 100, out.data());
  SLAMCAST_CUDA_CHECK_LAUNCH();
  EXPECT_EQ(out.to_host()[0], 100u);
  EXPECT_VALID(set);
}

// Read-only kernels (raycasting, allocation's first pass) look blocks up with
// cacheable loads: the same answers as the host's find for stored, displaced,
// erased and absent keys.
TEST_P(DeviceViewTest, UnchangingLookupsMatchFind) {
  HashMap<uint64_t, uint32_t> map(
      TableOptions{.capacity = 1 << 16, .backend = Backend::kCuda, .insertion = GetParam(), .grow = false});
  const std::vector<uint64_t> keys = distinct_keys(map.capacity() * 9 / 10, 61);
  std::vector<uint32_t> values(keys.size());
  for (size_t i = 0; i < keys.size(); ++i) values[i] = static_cast<uint32_t>(i * 3 + 1);
  map.insert(keys, values);
  map.erase(std::span<const uint64_t>(keys.data(), keys.size() / 4));
  std::vector<uint64_t> probes = keys;
  const std::vector<uint64_t> absent = distinct_keys(10000, 62);
  probes.insert(probes.end(), absent.begin(), absent.end());
  const FindResult<uint32_t> want = map.find(probes);
  cuda::DeviceBuffer<uint64_t> d_probes;
  d_probes.upload(probes);
  cuda::DeviceBuffer<uint32_t> d_out(probes.size());
  unchanging_lookups<<<cuda::grid_for(probes.size(), 256), 256>>>(map.view(), d_probes.data(), probes.size(),
                                                                  d_out.data());
  SLAMCAST_CUDA_CHECK_LAUNCH();
  const std::vector<uint32_t> got = d_out.to_host();
  size_t found = 0;
  for (size_t i = 0; i < probes.size(); ++i) {
    if (want.status[i] == Status::kFound) {
      ASSERT_EQ(got[i], want.values[i]) << "key " << i;
      ++found;
    } else {
      ASSERT_EQ(got[i], ~0u) << "key " << i;
    }
  }
  EXPECT_EQ(found, keys.size() - keys.size() / 4);
}

INSTANTIATE_TEST_SUITE_P(Insertions, DeviceViewTest, ::testing::Values(Insertion::kLockFree, Insertion::kLocked),
                         [](const ::testing::TestParamInfo<Insertion>& info) {
                           return info.param == Insertion::kLockFree ? std::string("lock_free") : std::string("locked");
                         });

}  // namespace
}  // namespace slamcast::hashing::testing
