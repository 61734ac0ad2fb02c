#pragma once
// The per-stream request rate limit: a token bucket that refills at `rate` tokens per second and
// holds at most `burst` (one second's worth by default), so a client may send short bursts but
// not more than `rate` messages per second on average. Not thread-safe: one stream's messages
// arrive one at a time.

#include <algorithm>
#include <chrono>

namespace slamcast::gateway {

class TokenBucket {
 public:
  using Clock = std::chrono::steady_clock;

  // rate <= 0: no limit. burst <= 0: max(rate, 1).
  explicit TokenBucket(double rate, double burst = 0, Clock::time_point now = Clock::now())
      : rate_(rate), burst_(burst > 0 ? burst : std::max(rate, 1.0)), tokens_(burst_), last_(now) {}

  // Takes one token; false when the bucket is empty (the message is over the limit).
  bool take(Clock::time_point now = Clock::now()) {
    if (rate_ <= 0) return true;
    const double elapsed = std::chrono::duration<double>(now - last_).count();
    if (elapsed > 0) {
      tokens_ = std::min(burst_, tokens_ + elapsed * rate_);
      last_ = now;
    }
    if (tokens_ < 1.0) return false;
    tokens_ -= 1.0;
    return true;
  }

  double rate() const { return rate_; }

 private:
  double rate_;
  double burst_;
  double tokens_;
  Clock::time_point last_;
};

}  // namespace slamcast::gateway
