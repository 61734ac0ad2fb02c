#pragma once
// SlotStore<T>: values at stable addresses, indexed by a 32-bit slot number (the value type of
// the scene's concurrent key -> slot maps). Slots live in fixed-size chunks that never move;
// a directory of chunk pointers sized for the maximum lets readers on any thread index a slot
// without a lock. Allocation and release are for one writer at a time (the scene's strand).

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "slamcast/core/error.h"

namespace slamcast::model_server {

template <class T, size_t kChunkSlots, size_t kMaxChunks>
class SlotStore {
  static_assert((kChunkSlots & (kChunkSlots - 1)) == 0, "chunk size is a power of two");

 public:
  static constexpr size_t kMaxSlots = kChunkSlots * kMaxChunks;

  SlotStore() : directory_(std::make_unique<std::atomic<T*>[]>(kMaxChunks)) {}
  ~SlotStore() {
    for (size_t c = 0; c < chunks_; ++c) delete[] directory_[c].load(std::memory_order_relaxed);
  }
  SlotStore(const SlotStore&) = delete;
  SlotStore& operator=(const SlotStore&) = delete;

  // A free slot (a released one first); Error(kResourceExhausted) at kMaxSlots.
  uint32_t allocate() {
    if (!free_.empty()) {
      const uint32_t slot = free_.back();
      free_.pop_back();
      ++used_;
      return slot;
    }
    if (next_ == kMaxSlots) throw Error(ErrorCode::kResourceExhausted, "scene holds the most blocks it can");
    if (next_ == chunks_ * kChunkSlots) {
      directory_[chunks_].store(new T[kChunkSlots](), std::memory_order_release);
      ++chunks_;
    }
    ++used_;
    return static_cast<uint32_t>(next_++);
  }
  void release(uint32_t slot) {
    free_.push_back(slot);
    --used_;
  }

  T& operator[](uint32_t slot) { return directory_[slot / kChunkSlots].load(std::memory_order_acquire)[slot % kChunkSlots]; }
  const T& operator[](uint32_t slot) const {
    return directory_[slot / kChunkSlots].load(std::memory_order_acquire)[slot % kChunkSlots];
  }

  size_t used() const { return used_.load(std::memory_order_relaxed); }
  size_t memory_bytes() const { return chunks_ * kChunkSlots * sizeof(T) + kMaxChunks * sizeof(T*); }

 private:
  std::unique_ptr<std::atomic<T*>[]> directory_;
  size_t chunks_ = 0;
  size_t next_ = 0;
  std::atomic<size_t> used_{0};
  std::vector<uint32_t> free_;
};

}  // namespace slamcast::model_server
