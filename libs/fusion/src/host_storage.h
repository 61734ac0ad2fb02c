#pragma once
// Host-side swap storage: 6 KiB per block in chunks that are never moved, so a
// stored block keeps its address; freed indices are reused first. The block map
// is its index (a map value with the host bit holds the index here).
//
// New memory page-faults on its first write, and swap-out writes every block
// it moves into fresh memory while the frame waits (about 300 faults per frame
// at 5 mm). So a background thread keeps a reserve of chunks whose pages are
// already in, and swap-out takes those; only a burst larger than the reserve
// still faults on the frame path.
//
// Not thread-safe: the pipeline's storage lock guards every call. The reserve
// has its own lock with the filling thread.

#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <new>
#include <thread>
#include <vector>

#include "slamcast/core/voxel.h"

namespace slamcast::fusion::detail {

class HostStorage {
 public:
  static constexpr uint32_t kChunkBlocks = 256;  // 1.5 MiB

  // Keeps at least `reserve_blocks` (rounded up to chunks) paged in ahead of
  // use, from the first chunk on; 0: chunks are allocated when needed.
  explicit HostStorage(uint32_t reserve_blocks = 0);
  HostStorage(const HostStorage&) = delete;
  HostStorage& operator=(const HostStorage&) = delete;

  // An index for a block that the caller writes to at(index) next (swap-out
  // reads the device's voxels straight into it).
  uint32_t acquire() {
    uint32_t index;
    if (!free_.empty()) {
      index = free_.back();
      free_.pop_back();
    } else {
      index = next_++;
      if (index / kChunkBlocks >= chunks_.size()) chunks_.push_back(next_chunk());
    }
    ++size_;
    return index;
  }
  void release(uint32_t index) {
    free_.push_back(index);
    --size_;
  }
  TsdfBlock& at(uint32_t index) { return chunks_[index / kChunkBlocks].get()[index % kChunkBlocks]; }
  const TsdfBlock& at(uint32_t index) const { return chunks_[index / kChunkBlocks].get()[index % kChunkBlocks]; }

  size_t size() const { return size_; }
  // In use and in the reserve.
  size_t bytes() const;
  // Chunks that acquire() allocated itself, not from the reserve (their pages
  // fault in as the caller writes them).
  uint64_t chunks_on_demand() const { return chunks_on_demand_; }
  // Chunks ready in the reserve now.
  size_t reserve_chunks() const;

 private:
  struct FreeChunk {
    void operator()(TsdfBlock* p) const { ::operator delete(p, std::align_val_t{alignof(TsdfBlock)}); }
  };
  using Chunk = std::unique_ptr<TsdfBlock, FreeChunk>;

  // Uninitialised: every block is written before it is read (acquire()).
  // TsdfBlock is an aggregate (an implicit-lifetime type): the allocation
  // creates its objects.
  static Chunk allocate_chunk();
  static void page_in(Chunk& chunk);
  Chunk next_chunk();
  void fill_reserve(std::stop_token stop);

  std::vector<Chunk> chunks_;
  std::vector<uint32_t> free_;
  uint32_t next_ = 0;
  size_t size_ = 0;
  uint64_t chunks_on_demand_ = 0;

  const size_t reserve_target_;  // chunks
  mutable std::mutex reserve_mutex_;
  std::condition_variable_any reserve_wanted_;
  std::vector<Chunk> reserve_;
  bool reserve_started_ = false;
  std::jthread filler_;  // last: stopped and joined before the reserve goes
};

}  // namespace slamcast::fusion::detail
