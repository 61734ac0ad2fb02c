#pragma once
// An exploration session: its stream set (the keys of MC blocks it has not received in their
// latest version), its place in the scene's generation journal, and the batches it was sent
// but has not acknowledged (at-least-once delivery across reconnects, explore.proto).
// A session outlives its calls: it stays resumable for the session TTL after the last one.

#include <chrono>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "slamcast/codec/block_batch.h"
#include "slamcast/core/block_key.h"
#include "slamcast/hashing/hash_set.h"

namespace slamcast::model_server {

using Clock = std::chrono::steady_clock;

class ExploreStream;

class Session {
 public:
  // Unacknowledged batches are forgotten (counted as delivered) beyond this many keys.
  static constexpr size_t kMaxUnacknowledgedKeys = 1 << 16;

  Session(std::string id, uint64_t peer_id, uint64_t base_version, size_t expected_blocks);

  const std::string& id() const { return id_; }
  uint64_t peer_id() const { return peer_id_; }
  // The model version when the session was created: keys whose surface ended before it were
  // never sent to this session.
  uint64_t base_version() const { return base_version_; }

  hashing::HashSet<BlockKey>& pending() { return pending_; }
  const hashing::HashSet<BlockKey>& pending() const { return pending_; }
  // Gives the set's memory back once it has drained (after requests).
  void shrink_pending();

  // Generation-journal cursor; read and written under the scene journal's lock.
  uint64_t& journal_cursor() { return journal_cursor_; }
  // Held while keys are taken from the set (one request of the session at a time).
  std::mutex& take_mutex() { return take_mutex_; }

  // Delivery bookkeeping. A batch with these keys (blocks and removals) is about to be sent;
  // returns its batch_sequence.
  uint64_t record_batch(std::vector<BlockKey> keys);
  // The client applied every batch up to `sequence`.
  void acknowledge(uint64_t sequence);
  // Resumption: removes and returns the keys of the batches after `acknowledged`.
  std::vector<BlockKey> take_unacknowledged(uint64_t acknowledged);
  size_t unacknowledged_keys() const;

  // The call serving the session now (at most one), and when the last one ended (a new
  // session counts as detached since its creation until its first call attaches).
  struct Attachment {
    std::weak_ptr<ExploreStream> stream;
    bool attached = false;
    Clock::time_point detached_at{};
    bool retired = false;  // expired and being removed: never attached again
  };
  // Attaches `stream` and sets `previous` to the stream it replaces (still open), if any; false
  // (nothing attached) when the session was retired.
  bool attach(const std::shared_ptr<ExploreStream>& stream, std::shared_ptr<ExploreStream>& previous);
  // Detaches `stream` if it is the attached one; true when it was.
  bool detach(const ExploreStream* stream, Clock::time_point now);
  std::shared_ptr<ExploreStream> stream() const;
  // Detached for longer than ttl at `now`.
  bool expired(Clock::time_point now, Clock::duration ttl) const;
  // Retires the session if it is expired at `now` (true): checked and decided at once, so that
  // a call resuming it at the same time either attaches first (and it is not expired) or is
  // refused by attach() and starts a fresh session. The caller then removes it from the scene.
  bool retire_if_expired(Clock::time_point now, Clock::duration ttl);
  bool attached() const;

 private:
  struct Unacknowledged {
    uint64_t sequence;
    std::vector<BlockKey> keys;
  };

  const std::string id_;
  const uint64_t peer_id_;
  const uint64_t base_version_;
  hashing::HashSet<BlockKey> pending_;
  uint64_t journal_cursor_ = 0;
  std::mutex take_mutex_;

  mutable std::mutex mutex_;
  uint64_t next_sequence_ = 1;
  std::deque<Unacknowledged> unacknowledged_;
  size_t unacknowledged_keys_ = 0;
  Attachment attachment_;
};

}  // namespace slamcast::model_server
