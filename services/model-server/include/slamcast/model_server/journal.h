#pragma once
// The generation journal of a scene: the keys of MC blocks in the order they were (re)generated,
// shared by all sessions. A session serves generation-order requests by walking the journal
// from its cursor and taking the keys that are in its stream set. Keys are inserted into the
// sets before they are appended here, so a key in a set always has an entry at or after the
// session's cursor (what a walk misses, e.g. keys put back after a reconnect, the scene takes
// from the set directly). Compaction keeps the newest entry per live key.

#include <cstdint>
#include <functional>
#include <shared_mutex>
#include <span>
#include <vector>

#include "slamcast/core/block_key.h"

namespace slamcast::model_server {

class GenerationJournal {
 public:
  void append(std::span<const BlockKey> keys);
  size_t size() const;

  // Walks entries from `cursor` on, calling take(key) (true: the key was taken), until `limit`
  // keys were taken or the journal ends; advances `cursor` past the entries it read. Holds the
  // shared lock for at most kWalkChunk entries at a time, so appends are never held up long.
  size_t walk(uint64_t& cursor, size_t limit, const std::function<bool(BlockKey)>& take) const;

  // Keeps only the newest entry of each key for which live(key) holds and moves every cursor
  // in `cursors` to the same place among the kept entries.
  void compact(const std::function<bool(BlockKey)>& live, std::span<uint64_t* const> cursors);

  static constexpr size_t kWalkChunk = 4096;

 private:
  mutable std::shared_mutex mutex_;
  std::vector<BlockKey> entries_;
};

}  // namespace slamcast::model_server
