#pragma once
// Adaptive request rate and size of an exploration client: the client pulls, so it asks for as
// much as its own decoding and meshing can take. While the local backlog (blocks received but
// not yet meshed) stays small, each answer that still leaves blocks pending at the server grows
// the request size and then the rate (multiplicatively, up to the limits); once the backlog
// exceeds what two requests bring, both shrink by half and no request goes out until it falls
// below high_water again. With nothing pending the client polls at idle_rate_hz for changes.

#include <chrono>
#include <cstddef>
#include <cstdint>

namespace slamcast::client {

struct RateLimits {
  double min_rate_hz = 5;
  double max_rate_hz = 100;    // the paper's benchmark rate; gateways allow 200 messages/s
  double initial_rate_hz = 30;
  double idle_rate_hz = 4;     // nothing pending: poll for changes of the model
  uint32_t min_blocks = 64;
  uint32_t max_blocks = 4096;
  uint32_t initial_blocks = 256;
  double grow = 1.25;          // factor per answer while the meshing keeps up
  size_t max_in_flight = 2;    // pipelined requests
};

class RateController {
 public:
  using Clock = std::chrono::steady_clock;

  explicit RateController(RateLimits limits = {});

  // Server limits from the welcome (0 = none): request size and rate never exceed them.
  void set_server_limits(uint32_t max_blocks_per_request, double max_requests_per_second);

  // An answer arrived: `blocks` received, `pending` still queued at the server, `backlog` the
  // local blocks not yet meshed.
  void on_answer(size_t blocks, uint64_t pending, size_t backlog);
  // The server refused a request as over its limits (RESOURCE_EXHAUSTED).
  void on_refused();

  // Whether a request may go out now (rate, in-flight limit and backlog), given `in_flight`
  // unanswered requests.
  bool may_send(Clock::time_point now, size_t in_flight, size_t backlog) const;
  // Records a request sent at `now`; returns its size.
  uint32_t on_sent(Clock::time_point now);
  // When may_send() can next become true by time alone.
  Clock::time_point next_send() const { return next_send_; }

  double rate_hz() const { return rate_hz_; }
  uint32_t blocks() const { return blocks_; }
  bool idle() const { return idle_; }
  // The backlog above which no request goes out.
  size_t high_water() const { return 2 * static_cast<size_t>(blocks_); }

 private:
  double effective_max_rate() const;
  uint32_t effective_max_blocks() const;

  RateLimits limits_;
  uint32_t server_max_blocks_ = 0;
  double server_max_rate_ = 0;
  double rate_hz_;
  uint32_t blocks_;
  bool idle_ = false;
  Clock::time_point next_send_{};
};

}  // namespace slamcast::client
