#include "slamcast/fusion/stream_ema.h"

#include <cmath>

#include "slamcast/core/error.h"

namespace slamcast::fusion {

StreamSetEma::StreamSetEma(double tau_seconds) : tau_(tau_seconds) {
  require(tau_seconds > 0.0 && std::isfinite(tau_seconds), ErrorCode::kInvalidArgument, "EMA: tau must be positive");
}

double StreamSetEma::add(double t, double size) {
  if (!last_time_) {
    value_ = size;
  } else if (t > *last_time_) {
    const double a = (t - *last_time_) / tau_;
    const double u = std::exp(-a);
    const double v = -std::expm1(-a) / a;  // (1 - u) / a without cancellation
    // 1 - v = a/2 - a^2/6 + a^3/24 - ...: the series where 1 - v would cancel.
    const double one_minus_v = a < 1e-3 ? a * (0.5 - a * (1.0 / 6.0 - a * (1.0 / 24.0 - a / 120.0))) : 1.0 - v;
    value_ = u * value_ + (v - u) * last_sample_ + one_minus_v * size;
  } else {
    t = *last_time_;
  }
  last_time_ = t;
  last_sample_ = size;
  return value_;
}

PrefetchRule::PrefetchRule(double threshold, double interval_seconds, double tau_seconds)
    : threshold_(threshold), interval_(interval_seconds), ema_(tau_seconds) {
  require(interval_seconds >= 0.0, ErrorCode::kInvalidArgument, "prefetch: the interval must not be negative");
}

bool PrefetchRule::update(double t, double stream_set_size) {
  ema_.add(t, stream_set_size);
  if (!last_prefetch_) {
    last_prefetch_ = t;
    return false;
  }
  if (ema_.value() < threshold_ && t - *last_prefetch_ >= interval_) {
    last_prefetch_ = t;
    return true;
  }
  return false;
}

}  // namespace slamcast::fusion
