#include "slamcast/client/rate_control.h"

#include <algorithm>
#include <cmath>

#include "slamcast/core/error.h"

namespace slamcast::client {

RateController::RateController(RateLimits limits) : limits_(limits) {
  require(limits.min_rate_hz > 0 && limits.min_rate_hz <= limits.max_rate_hz && limits.idle_rate_hz > 0,
          ErrorCode::kInvalidArgument, "rate limits: need 0 < min_rate_hz <= max_rate_hz and idle_rate_hz > 0");
  require(limits.min_blocks >= 1 && limits.min_blocks <= limits.max_blocks, ErrorCode::kInvalidArgument,
          "rate limits: need 1 <= min_blocks <= max_blocks");
  require(limits.grow > 1.0 && limits.max_in_flight >= 1, ErrorCode::kInvalidArgument,
          "rate limits: need grow > 1 and max_in_flight >= 1");
  rate_hz_ = std::clamp(limits.initial_rate_hz, limits.min_rate_hz, limits.max_rate_hz);
  blocks_ = std::clamp(limits.initial_blocks, limits.min_blocks, limits.max_blocks);
}

double RateController::effective_max_rate() const {
  // Stay a little below the server's rate limit: requests and their answers jitter.
  return server_max_rate_ > 0 ? std::min(limits_.max_rate_hz, 0.9 * server_max_rate_) : limits_.max_rate_hz;
}

uint32_t RateController::effective_max_blocks() const {
  return server_max_blocks_ > 0 ? std::min(limits_.max_blocks, server_max_blocks_) : limits_.max_blocks;
}

void RateController::set_server_limits(uint32_t max_blocks_per_request, double max_requests_per_second) {
  server_max_blocks_ = max_blocks_per_request;
  server_max_rate_ = max_requests_per_second;
  rate_hz_ = std::min(rate_hz_, effective_max_rate());
  blocks_ = std::min(blocks_, effective_max_blocks());
}

void RateController::on_answer(size_t blocks, uint64_t pending, size_t backlog) {
  idle_ = pending == 0;
  if (backlog > high_water()) {
    // Meshing fell behind: halve what comes in.
    blocks_ = std::max(limits_.min_blocks, blocks_ / 2);
    rate_hz_ = std::max(limits_.min_rate_hz, rate_hz_ / 2);
    return;
  }
  if (idle_ || backlog > blocks_) return;
  // Keeping up with more waiting at the server: larger requests first (fewer messages), then
  // more of them.
  const uint32_t max_blocks = effective_max_blocks();
  if (blocks_ < max_blocks) {
    blocks_ = std::min<uint32_t>(max_blocks, static_cast<uint32_t>(std::ceil(blocks_ * limits_.grow)));
  } else {
    rate_hz_ = std::min(effective_max_rate(), rate_hz_ * limits_.grow);
  }
}

void RateController::on_refused() {
  rate_hz_ = std::max(std::min(limits_.min_rate_hz, effective_max_rate()), rate_hz_ / 2);
  blocks_ = std::max(std::min(limits_.min_blocks, effective_max_blocks()), blocks_ / 2);
}

bool RateController::may_send(Clock::time_point now, size_t in_flight, size_t backlog) const {
  return now >= next_send_ && in_flight < (idle_ ? 1 : limits_.max_in_flight) && backlog <= high_water();
}

uint32_t RateController::on_sent(Clock::time_point now) {
  const double hz = idle_ ? std::min(limits_.idle_rate_hz, effective_max_rate()) : rate_hz_;
  next_send_ = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / hz));
  return blocks_;
}

}  // namespace slamcast::client
