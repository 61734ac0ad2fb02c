#pragma once
// The prefetch rule of paper section 4.1: the exponential moving average of the
// stream-set size over tau seconds with linear interpolation between samples,
// the operator of Zumbach and Mueller (2001) that paper equations 1 and 2 cite:
//
//   EMA(t_{n+1}) = u EMA(t_n) + (v - u) s_n + (1 - v) s_{n+1},
//   u = e^{-a},  v = (1 - u) / a,  a = (t_{n+1} - t_n) / tau.
//
// The paper prints the last weight as (1 - u); then the weights sum to
// 1 + v - u > 1 and a constant set size s reads as about 1.5 s at 30 Hz (a
// factor that moves with the frame rate), so the threshold would mean different
// things for different cameras. With (1 - v) the weights sum to 1, as in the
// cited operator: a constant size is its own average.
//
// The prefetch decision: the EMA is below a threshold and the last prefetch is
// at least `interval` seconds ago.

#include <optional>

namespace slamcast::fusion {

class StreamSetEma {
 public:
  // Throws Error(kInvalidArgument) unless tau > 0.
  explicit StreamSetEma(double tau_seconds = 5.0);

  // Adds sample `size` taken at time `t` (seconds) and returns the EMA. The
  // first sample starts the EMA at its value. A sample at a time not after the
  // previous one leaves the EMA as it is (the limit a -> 0) and replaces the
  // previous sample.
  double add(double t, double size);

  bool empty() const { return !last_time_; }
  double value() const { return value_; }

 private:
  double tau_;
  double value_ = 0.0;
  std::optional<double> last_time_;
  double last_sample_ = 0.0;
};

class PrefetchRule {
 public:
  // Throws Error(kInvalidArgument) unless tau > 0 and interval >= 0.
  PrefetchRule(double threshold, double interval_seconds = 5.0, double tau_seconds = 5.0);

  // Feeds the stream-set size at time t; true when the visible blocks are to be
  // queued now (then t becomes the time of the last prefetch). The first sample
  // counts as a prefetch at its time: the earliest prefetch is `interval` later,
  // once the EMA has seen that much of the session.
  bool update(double t, double stream_set_size);

  double ema() const { return ema_.value(); }
  std::optional<double> last_prefetch() const { return last_prefetch_; }

 private:
  double threshold_;
  double interval_;
  StreamSetEma ema_;
  std::optional<double> last_prefetch_;
};

}  // namespace slamcast::fusion
