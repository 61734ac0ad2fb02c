#include "slamcast/model_server/journal.h"

#include <algorithm>
#include <mutex>
#include <unordered_set>

namespace slamcast::model_server {

void GenerationJournal::append(std::span<const BlockKey> keys) {
  std::unique_lock lock(mutex_);
  entries_.insert(entries_.end(), keys.begin(), keys.end());
}

size_t GenerationJournal::size() const {
  std::shared_lock lock(mutex_);
  return entries_.size();
}

size_t GenerationJournal::walk(uint64_t& cursor, size_t limit, const std::function<bool(BlockKey)>& take) const {
  size_t taken = 0;
  while (taken < limit) {
    std::shared_lock lock(mutex_);
    if (cursor >= entries_.size()) break;
    const uint64_t end = std::min<uint64_t>(entries_.size(), cursor + kWalkChunk);
    while (cursor < end && taken < limit) {
      if (take(entries_[cursor])) ++taken;
      ++cursor;
    }
  }
  return taken;
}

void GenerationJournal::compact(const std::function<bool(BlockKey)>& live, std::span<uint64_t* const> cursors) {
  std::unique_lock lock(mutex_);
  // Newest entries win: mark from the back.
  std::vector<uint8_t> keep(entries_.size(), 0);
  std::unordered_set<uint64_t> seen;
  seen.reserve(entries_.size() / 2);
  for (size_t i = entries_.size(); i-- > 0;) {
    if (seen.insert(entries_[i].packed()).second && live(entries_[i])) keep[i] = 1;
  }
  // New index of old index i = kept entries before i.
  std::vector<uint64_t*> sorted(cursors.begin(), cursors.end());
  std::sort(sorted.begin(), sorted.end(), [](const uint64_t* a, const uint64_t* b) { return *a < *b; });
  size_t next_cursor = 0;
  size_t kept = 0;
  for (size_t i = 0; i <= entries_.size(); ++i) {
    while (next_cursor < sorted.size() && *sorted[next_cursor] <= i) *sorted[next_cursor++] = kept;
    if (i < entries_.size() && keep[i]) entries_[kept++] = entries_[i];
  }
  while (next_cursor < sorted.size()) *sorted[next_cursor++] = kept;
  entries_.resize(kept);
  entries_.shrink_to_fit();
}

}  // namespace slamcast::model_server
