#pragma once
// Host-side swap storage: 6 KiB per block in chunks that are never moved, so a
// stored block keeps its address; freed indices are reused first. The block map
// is its index (a map value with the host bit holds the index here).
// Not thread-safe: the pipeline's storage lock guards it.

#include <cstdint>
#include <memory>
#include <new>
#include <vector>

#include "slamcast/core/voxel.h"

namespace slamcast::fusion::detail {

class HostStorage {
 public:
  static constexpr uint32_t kChunkBlocks = 256;  // 1.5 MiB

  // An index for a block that the caller writes to at(index) next (swap-out
  // reads the device's voxels straight into it).
  uint32_t acquire() {
    uint32_t index;
    if (!free_.empty()) {
      index = free_.back();
      free_.pop_back();
    } else {
      index = next_++;
      if (index / kChunkBlocks >= chunks_.size()) chunks_.push_back(new_chunk());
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
  size_t bytes() const { return chunks_.size() * kChunkBlocks * sizeof(TsdfBlock) + free_.capacity() * 4; }

 private:
  struct FreeChunk {
    void operator()(TsdfBlock* p) const { ::operator delete(p, std::align_val_t{alignof(TsdfBlock)}); }
  };
  using Chunk = std::unique_ptr<TsdfBlock, FreeChunk>;
  // Uninitialised: every block is written before it is read (acquire()), so
  // the swap-out path does not also write 1.5 MiB of default voxels per chunk.
  // TsdfBlock is an aggregate (an implicit-lifetime type): the allocation
  // creates its objects.
  static Chunk new_chunk() {
    return Chunk(static_cast<TsdfBlock*>(
        ::operator new(kChunkBlocks * sizeof(TsdfBlock), std::align_val_t{alignof(TsdfBlock)})));
  }

  std::vector<Chunk> chunks_;
  std::vector<uint32_t> free_;
  uint32_t next_ = 0;
  size_t size_ = 0;
};

}  // namespace slamcast::fusion::detail
