#include "host_storage.h"

#include <unistd.h>

namespace slamcast::fusion::detail {

HostStorage::HostStorage(uint32_t reserve_blocks)
    : reserve_target_((static_cast<size_t>(reserve_blocks) + kChunkBlocks - 1) / kChunkBlocks) {}

size_t HostStorage::bytes() const {
  return (chunks_.size() + reserve_chunks()) * kChunkBlocks * sizeof(TsdfBlock) + free_.capacity() * 4;
}

size_t HostStorage::reserve_chunks() const {
  std::lock_guard lock(reserve_mutex_);
  return reserve_.size();
}

HostStorage::Chunk HostStorage::allocate_chunk() {
  return Chunk(static_cast<TsdfBlock*>(
      ::operator new(kChunkBlocks * sizeof(TsdfBlock), std::align_val_t{alignof(TsdfBlock)})));
}

void HostStorage::page_in(Chunk& chunk) {
  // One write per page makes the kernel map it; the contents stay unspecified.
  static const size_t page = static_cast<size_t>(sysconf(_SC_PAGESIZE));
  volatile unsigned char* bytes = reinterpret_cast<unsigned char*>(chunk.get());
  for (size_t at = 0; at < kChunkBlocks * sizeof(TsdfBlock); at += page) bytes[at] = 0;
}

HostStorage::Chunk HostStorage::next_chunk() {
  if (reserve_target_ > 0) {
    std::lock_guard lock(reserve_mutex_);
    if (!reserve_started_) {
      // The first chunk starts the reserve: a pipeline that never swaps out
      // keeps no reserve and no thread.
      reserve_started_ = true;
      filler_ = std::jthread([this](std::stop_token stop) { fill_reserve(stop); });
    } else if (!reserve_.empty()) {
      Chunk chunk = std::move(reserve_.back());
      reserve_.pop_back();
      reserve_wanted_.notify_one();
      return chunk;
    }
  }
  ++chunks_on_demand_;
  return allocate_chunk();
}

void HostStorage::fill_reserve(std::stop_token stop) {
  std::unique_lock lock(reserve_mutex_);
  while (reserve_wanted_.wait(lock, stop, [this] { return reserve_.size() < reserve_target_; })) {
    lock.unlock();
    Chunk chunk;
    try {
      chunk = allocate_chunk();
    } catch (const std::bad_alloc&) {
      return;  // out of memory: the frame path allocates (and reports it) itself
    }
    page_in(chunk);
    lock.lock();
    reserve_.push_back(std::move(chunk));
  }
}

}  // namespace slamcast::fusion::detail
