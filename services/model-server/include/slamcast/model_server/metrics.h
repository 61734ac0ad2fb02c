#pragma once
// The model server's Prometheus series (names and labels as in docs/services.md).

#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "slamcast/rpc/metrics.h"

namespace slamcast::model_server {

// The series of one scene (label scene="<id>").
struct SceneMetrics {
  prometheus::Counter* ingest_in = nullptr;    // bytes_total{rpc="ingest",direction="in"}
  prometheus::Counter* ingest_out = nullptr;   // bytes_total{rpc="ingest",direction="out"}
  prometheus::Counter* explore_in = nullptr;   // bytes_total{rpc="explore",direction="in"}
  prometheus::Counter* explore_out = nullptr;  // bytes_total{rpc="explore",direction="out"}
  prometheus::Gauge* active_sessions = nullptr;
  prometheus::Gauge* model_blocks = nullptr;
};

class ServerMetrics {
 public:
  explicit ServerMetrics(rpc::Metrics& metrics);

  // Created on first use; the same pointers for the same scene afterwards.
  SceneMetrics scene(const std::string& scene_id);

  prometheus::Counter& blocks_sent;
  prometheus::Gauge& stream_set_blocks;
  prometheus::Gauge& scenes;
  prometheus::Histogram& request_latency;
  prometheus::Histogram& ingest_lag;
  prometheus::Counter& scenes_moved;
  // Handoffs of stored copies to their owners (this server sending), the copies it deleted
  // after a handoff or a refusal, the bytes it sent, and the handoffs it took in completely.
  prometheus::Counter& handoffs_started;
  prometheus::Counter& handoffs_completed;
  prometheus::Counter& handoffs_failed;
  prometheus::Counter& handoffs_refused;
  prometheus::Counter& copies_dropped;
  prometheus::Counter& handoff_sent_bytes;
  prometheus::Counter& handoffs_received;
  prometheus::Counter& handoffs_declined;
  // Viewers' hellos for scenes this server does not hold, by answer (ingest.proto, step 8):
  // an announced handoff, a peer holds it, nobody does, too many lookups at once; and the
  // FindScene calls to peers that failed or timed out.
  prometheus::Counter& lookups_arriving;
  prometheus::Counter& lookups_held;
  prometheus::Counter& lookups_not_found;
  prometheus::Counter& lookups_busy;
  prometheus::Counter& peer_queries_failed;

 private:
  rpc::Metrics& metrics_;
  std::mutex mutex_;
  std::map<std::string, SceneMetrics> scenes_;
};

}  // namespace slamcast::model_server
