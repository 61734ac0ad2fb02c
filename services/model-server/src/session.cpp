#include "slamcast/model_server/session.h"

#include <algorithm>

namespace slamcast::model_server {
namespace {

hashing::TableOptions set_options(size_t expected_blocks) {
  hashing::TableOptions options;
  // The smallest table that holds the whole model below 95% load: a fresh session fills
  // without growing, at 10 bytes per slot (the memory bound per queued key is 10 / load).
  options.capacity = std::max<size_t>(1024, expected_blocks + expected_blocks / 20);
  return options;
}

}  // namespace

Session::Session(std::string id, uint64_t peer_id, uint64_t base_version, size_t expected_blocks)
    : id_(std::move(id)), peer_id_(peer_id), base_version_(base_version), pending_(set_options(expected_blocks)) {
  attachment_.detached_at = Clock::now();
}

void Session::shrink_pending() {
  // A drained set keeps its slots until rehashed; give most of them back once it is mostly
  // empty, so an idle session costs little. Growth brings them back when the model changes.
  const size_t capacity = pending_.capacity();
  if (capacity <= 8192) return;
  const size_t size = pending_.size();
  if (size * 16 < capacity) pending_.rehash(std::max<size_t>(4 * size, 1024));
}

uint64_t Session::record_batch(std::vector<BlockKey> keys) {
  std::lock_guard lock(mutex_);
  const uint64_t sequence = next_sequence_++;
  unacknowledged_keys_ += keys.size();
  unacknowledged_.push_back({sequence, std::move(keys)});
  while (unacknowledged_keys_ > kMaxUnacknowledgedKeys && unacknowledged_.size() > 1) {
    unacknowledged_keys_ -= unacknowledged_.front().keys.size();
    unacknowledged_.pop_front();
  }
  return sequence;
}

void Session::acknowledge(uint64_t sequence) {
  std::lock_guard lock(mutex_);
  while (!unacknowledged_.empty() && unacknowledged_.front().sequence <= sequence) {
    unacknowledged_keys_ -= unacknowledged_.front().keys.size();
    unacknowledged_.pop_front();
  }
}

std::vector<BlockKey> Session::take_unacknowledged(uint64_t acknowledged) {
  std::lock_guard lock(mutex_);
  std::vector<BlockKey> keys;
  while (!unacknowledged_.empty()) {
    auto& batch = unacknowledged_.front();
    if (batch.sequence > acknowledged) keys.insert(keys.end(), batch.keys.begin(), batch.keys.end());
    unacknowledged_keys_ -= batch.keys.size();
    unacknowledged_.pop_front();
  }
  return keys;
}

size_t Session::unacknowledged_keys() const {
  std::lock_guard lock(mutex_);
  return unacknowledged_keys_;
}

bool Session::attach(const std::shared_ptr<ExploreStream>& stream, std::shared_ptr<ExploreStream>& previous) {
  std::lock_guard lock(mutex_);
  previous.reset();
  if (attachment_.retired) return false;
  if (attachment_.attached) previous = attachment_.stream.lock();
  attachment_.stream = stream;
  attachment_.attached = true;
  return true;
}

bool Session::detach(const ExploreStream* stream, Clock::time_point now) {
  std::lock_guard lock(mutex_);
  if (!attachment_.attached) return false;
  const auto current = attachment_.stream.lock();
  if (current && current.get() != stream) return false;
  attachment_.attached = false;
  attachment_.stream.reset();
  attachment_.detached_at = now;
  return true;
}

std::shared_ptr<ExploreStream> Session::stream() const {
  std::lock_guard lock(mutex_);
  return attachment_.attached ? attachment_.stream.lock() : nullptr;
}

bool Session::attached() const {
  std::lock_guard lock(mutex_);
  return attachment_.attached;
}

bool Session::expired(Clock::time_point now, Clock::duration ttl) const {
  std::lock_guard lock(mutex_);
  return attachment_.retired || (!attachment_.attached && now - attachment_.detached_at > ttl);
}

bool Session::retire_if_expired(Clock::time_point now, Clock::duration ttl) {
  std::lock_guard lock(mutex_);
  if (attachment_.attached || now - attachment_.detached_at <= ttl) return false;
  attachment_.retired = true;
  return true;
}

}  // namespace slamcast::model_server
