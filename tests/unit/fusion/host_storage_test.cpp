// Host swap storage: stable addresses, index reuse, and the paged-in reserve.
#include "host_storage.h"

#include <gtest/gtest.h>

#include <chrono>
#include <set>
#include <thread>
#include <vector>

namespace slamcast::fusion::detail {
namespace {

constexpr uint32_t kChunk = HostStorage::kChunkBlocks;

// The reserve fills on its own thread: wait for it (bounded, so a reserve that
// never fills fails the test instead of hanging it).
bool reserve_reaches(const HostStorage& storage, size_t chunks) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (storage.reserve_chunks() < chunks) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return true;
}

void mark(TsdfBlock& block, uint32_t index) {
  for (int v = 0; v < kBlockVoxels; ++v) block.voxels[v].tsdf = static_cast<float>(index) + 1e-3f * v;
}

bool marked(const TsdfBlock& block, uint32_t index) {
  for (int v = 0; v < kBlockVoxels; ++v) {
    if (block.voxels[v].tsdf != static_cast<float>(index) + 1e-3f * v) return false;
  }
  return true;
}

TEST(HostStorageTest, BlocksKeepTheirAddressAndContentsAndFreedIndicesComeFirst) {
  for (uint32_t reserve : {0u, 2 * kChunk}) {
    SCOPED_TRACE(reserve);
    HostStorage storage(reserve);
    std::vector<uint32_t> indices;
    std::vector<const TsdfBlock*> addresses;
    for (uint32_t i = 0; i < 5 * kChunk + 3; ++i) {
      const uint32_t index = storage.acquire();
      mark(storage.at(index), index);
      indices.push_back(index);
      addresses.push_back(&storage.at(index));
    }
    EXPECT_EQ(std::set<uint32_t>(indices.begin(), indices.end()).size(), indices.size());
    EXPECT_EQ(storage.size(), indices.size());
    for (size_t i = 0; i < indices.size(); ++i) {
      ASSERT_EQ(&storage.at(indices[i]), addresses[i]);
      ASSERT_TRUE(marked(storage.at(indices[i]), indices[i])) << indices[i];
    }
    storage.release(indices[7]);
    storage.release(indices[300]);
    EXPECT_EQ(storage.size(), indices.size() - 2);
    const uint32_t a = storage.acquire(), b = storage.acquire();
    EXPECT_EQ(std::set<uint32_t>({a, b}), std::set<uint32_t>({indices[7], indices[300]}));
    EXPECT_GE(storage.bytes(), 6 * size_t{kChunk} * sizeof(TsdfBlock));
  }
}

TEST(HostStorageTest, WithoutReserveEveryChunkIsAllocatedOnDemand) {
  HostStorage storage(0);
  for (uint32_t i = 0; i < 3 * kChunk; ++i) storage.acquire();
  EXPECT_EQ(storage.chunks_on_demand(), 3u);
  EXPECT_EQ(storage.reserve_chunks(), 0u);
}

TEST(HostStorageTest, ReserveServesChunksAfterTheFirstAndRefills) {
  HostStorage storage(3 * kChunk - 10);  // rounds up to 3 chunks
  EXPECT_EQ(storage.reserve_chunks(), 0u) << "no reserve before the first swap-out";
  storage.acquire();
  EXPECT_EQ(storage.chunks_on_demand(), 1u);
  ASSERT_TRUE(reserve_reaches(storage, 3));
  EXPECT_EQ(storage.bytes(), 4 * size_t{kChunk} * sizeof(TsdfBlock));
  // Three more chunks' worth comes from the reserve.
  for (uint32_t i = 1; i < 4 * kChunk; ++i) storage.acquire();
  EXPECT_EQ(storage.chunks_on_demand(), 1u);
  // And it is topped up again to three chunks ahead.
  ASSERT_TRUE(reserve_reaches(storage, 3));
  for (uint32_t i = 0; i < 3 * kChunk; ++i) {
    const uint32_t index = storage.acquire();
    mark(storage.at(index), index);
    ASSERT_TRUE(marked(storage.at(index), index));
  }
  EXPECT_EQ(storage.chunks_on_demand(), 1u);
}

TEST(HostStorageTest, ABurstLargerThanTheReserveStillGetsEveryBlock) {
  HostStorage storage(kChunk);
  std::vector<uint32_t> indices;
  for (uint32_t i = 0; i < 20 * kChunk; ++i) indices.push_back(storage.acquire());
  EXPECT_EQ(std::set<uint32_t>(indices.begin(), indices.end()).size(), indices.size());
  EXPECT_GE(storage.chunks_on_demand(), 1u);
  EXPECT_LE(storage.chunks_on_demand(), 20u);
}

}  // namespace
}  // namespace slamcast::fusion::detail
