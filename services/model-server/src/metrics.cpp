#include "slamcast/model_server/metrics.h"

namespace slamcast::model_server {
namespace {

constexpr const char* kBytes = "slamcast_model_server_bytes_total";
constexpr const char* kBytesHelp = "Bytes of the messages received (in) and sent (out), by RPC and scene";
constexpr const char* kLookups = "slamcast_model_server_scene_lookups_total";
constexpr const char* kLookupsHelp =
    "Viewers' hellos for scenes this server does not hold, by answer: an announced handoff (arriving), another "
    "model server holds it (held_elsewhere), nobody does (not_found), too many lookups at once (busy)";

}  // namespace

ServerMetrics::ServerMetrics(rpc::Metrics& metrics)
    : blocks_sent(metrics.counter("slamcast_model_server_blocks_sent_total", "MC blocks sent to viewers")),
      stream_set_blocks(metrics.gauge("slamcast_model_server_stream_set_blocks",
                                      "Blocks waiting in the stream sets of all sessions")),
      scenes(metrics.gauge("slamcast_model_server_scenes", "Scenes this server holds")),
      request_latency(metrics.histogram("slamcast_model_server_request_latency_seconds",
                                        "From a block request's arrival to its batch being queued for sending",
                                        rpc::Metrics::latency_buckets())),
      ingest_lag(metrics.histogram("slamcast_model_server_ingest_lag_seconds",
                                   "From a sequenced ingest message's arrival to its changes being in the stream sets",
                                   rpc::Metrics::latency_buckets())),
      scenes_moved(metrics.counter("slamcast_model_server_scenes_moved_total",
                                   "Scenes whose capture moved to another model server (their viewers were sent there)")),
      handoffs_started(metrics.counter("slamcast_model_server_handoffs_started_total",
                                       "Handoffs of a stored copy to the scene's owner begun by this server")),
      handoffs_completed(metrics.counter("slamcast_model_server_handoffs_completed_total",
                                         "Handoffs the owner acknowledged completely (the copy here was deleted)")),
      handoffs_failed(metrics.counter("slamcast_model_server_handoffs_failed_total",
                                      "Handoffs that broke off or were turned away for now (the copy stays; retried)")),
      handoffs_refused(metrics.counter("slamcast_model_server_handoffs_refused_total",
                                       "Handoffs the owner refused because it holds the scene at a revision as new")),
      copies_dropped(metrics.counter("slamcast_model_server_copies_dropped_total",
                                     "Stored copies of scenes this server deleted because their owner holds them")),
      handoff_sent_bytes(metrics.counter("slamcast_model_server_handoff_sent_bytes_total",
                                         "Bytes of the Ingest messages of handoffs sent by this server")),
      handoffs_received(metrics.counter("slamcast_model_server_handoffs_received_total",
                                        "Handoffs into this server that completed (EndOfScene applied)")),
      handoffs_declined(metrics.counter("slamcast_model_server_handoffs_declined_total",
                                        "Handoffs into this server refused: it holds the scene at a revision as new")),
      lookups_arriving(metrics.counter(kLookups, kLookupsHelp, {{"answer", "arriving"}})),
      lookups_held(metrics.counter(kLookups, kLookupsHelp, {{"answer", "held_elsewhere"}})),
      lookups_not_found(metrics.counter(kLookups, kLookupsHelp, {{"answer", "not_found"}})),
      lookups_busy(metrics.counter(kLookups, kLookupsHelp, {{"answer", "busy"}})),
      peer_queries_failed(metrics.counter("slamcast_model_server_peer_queries_failed_total",
                                          "FindScene calls to other model servers that failed or timed out")),
      metrics_(metrics) {}

SceneMetrics ServerMetrics::scene(const std::string& scene_id) {
  std::lock_guard lock(mutex_);
  auto it = scenes_.find(scene_id);
  if (it != scenes_.end()) return it->second;
  SceneMetrics m;
  auto bytes = [&](const char* rpc, const char* direction) {
    return &metrics_.counter(kBytes, kBytesHelp, {{"rpc", rpc}, {"direction", direction}, {"scene", scene_id}});
  };
  m.ingest_in = bytes("ingest", "in");
  m.ingest_out = bytes("ingest", "out");
  m.explore_in = bytes("explore", "in");
  m.explore_out = bytes("explore", "out");
  m.active_sessions = &metrics_.gauge("slamcast_model_server_active_sessions", "Viewers connected now, by scene",
                                      {{"scene", scene_id}});
  m.model_blocks = &metrics_.gauge("slamcast_model_server_model_blocks", "MC blocks with a surface, by scene",
                                   {{"scene", scene_id}});
  scenes_.emplace(scene_id, m);
  return m;
}

}  // namespace slamcast::model_server
