#pragma once
// The reconstruction service's Prometheus series (docs/services.md).

#include <string>

#include "slamcast/rpc/metrics.h"

namespace slamcast::reconstruction {

struct ServiceMetrics {
  explicit ServiceMetrics(rpc::Metrics& metrics);

  prometheus::Counter& frames_received;
  prometheus::Counter& frames_fused;
  prometheus::Counter& frames_dropped;
  prometheus::Counter& frames_rejected;
  prometheus::Counter& tracking_lost;
  prometheus::Histogram& stage_wait;    // arrival -> decoding starts (queued behind earlier frames)
  prometheus::Histogram& stage_decode;
  prometheus::Histogram& stage_upload;
  prometheus::Histogram& stage_raycast;
  prometheus::Histogram& stage_track;
  prometheus::Histogram& stage_allocate;
  prometheus::Histogram& stage_integrate;
  prometheus::Histogram& stage_swap;
  prometheus::Histogram& stage_fuse;    // the whole pipeline call (the stages above and what lies between)
  prometheus::Histogram& stage_encode;
  prometheus::Counter& sent_bytes;
  prometheus::Counter& sent_blocks;
  prometheus::Counter& reconnects;
  prometheus::Counter& migrations;
  prometheus::Histogram& ack_latency;
  prometheus::Gauge& stream_set_blocks;
  prometheus::Gauge& unacked_bytes;
  prometheus::Family<prometheus::Gauge>& sessions;
};

}  // namespace slamcast::reconstruction
