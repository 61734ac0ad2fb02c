#include "metrics.h"

namespace slamcast::reconstruction {
namespace {

constexpr const char* kFrames = "slamcast_reconstruction_frames_total";
constexpr const char* kFramesHelp = "Capture frames by what became of them (received, fused, dropped, rejected)";
constexpr const char* kStage = "slamcast_reconstruction_stage_seconds";
constexpr const char* kStageHelp = "Time per frame (or package, for encode) in each stage";

prometheus::Histogram& stage(rpc::Metrics& m, const char* name) {
  return m.histogram(kStage, kStageHelp, rpc::Metrics::latency_buckets(), {{"stage", name}});
}

}  // namespace

ServiceMetrics::ServiceMetrics(rpc::Metrics& m)
    : frames_received(m.counter(kFrames, kFramesHelp, {{"state", "received"}})),
      frames_fused(m.counter(kFrames, kFramesHelp, {{"state", "fused"}})),
      frames_dropped(m.counter(kFrames, kFramesHelp, {{"state", "dropped"}})),
      frames_rejected(m.counter(kFrames, kFramesHelp, {{"state", "rejected"}})),
      tracking_lost(m.counter("slamcast_reconstruction_tracking_lost_total", "Frames not fused because tracking failed")),
      stage_wait(stage(m, "wait")),
      stage_decode(stage(m, "decode")),
      stage_upload(stage(m, "upload")),
      stage_raycast(stage(m, "raycast")),
      stage_track(stage(m, "track")),
      stage_allocate(stage(m, "allocate")),
      stage_integrate(stage(m, "integrate")),
      stage_swap(stage(m, "swap")),
      stage_fuse(stage(m, "fuse")),
      stage_encode(stage(m, "encode")),
      sent_bytes(m.counter("slamcast_reconstruction_sent_bytes_total",
                           "Bytes of Ingest messages handed to the model-server connections (resends included)")),
      sent_blocks(m.counter("slamcast_reconstruction_sent_blocks_total", "TSDF blocks packaged for the model server")),
      reconnects(m.counter("slamcast_reconstruction_model_server_reconnects_total",
                           "Ingest calls opened again after the previous one failed")),
      migrations(m.counter("slamcast_reconstruction_migrations_total",
                           "Capture sessions moved to another model server because the scene's owner changed")),
      ack_latency(m.histogram("slamcast_reconstruction_ack_latency_seconds",
                              "From the arrival of the newest frame in a package to the model server's durable ack",
                              rpc::Metrics::latency_buckets())),
      stream_set_blocks(m.gauge("slamcast_reconstruction_stream_set_blocks",
                                "Blocks waiting in the stream sets of all sessions")),
      unacked_bytes(m.gauge("slamcast_reconstruction_unacknowledged_bytes",
                            "Package bytes kept for resending until the model server acknowledges them")),
      sessions(m.gauge_family("slamcast_reconstruction_sessions", "Capture sessions by the device they run on")) {}

}  // namespace slamcast::reconstruction
