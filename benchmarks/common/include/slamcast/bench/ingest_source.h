#pragma once
// The capture side of a model server's Ingest call for the benchmarks: the hello of a scene,
// then pre-encoded TSDF batches numbered from 1, with the server's acknowledgements awaited
// when the caller wants them. Create it with std::make_shared (an rpc::ClientBidiStream).

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>

#include "slamcast/rpc/stream.h"
#include "slamcast/v1/ingest.grpc.pb.h"

namespace slamcast::bench {

struct BlockModel;

class IngestSource final : public rpc::ClientBidiStream<v1::IngestRequest, v1::IngestResponse> {
 public:
  IngestSource();
  // Starts the call with its hello (truncation: 4 voxels).
  void open(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene, float voxel_size,
            const std::string& source_id = "bench-capture");
  // Queues one tsdf-shuffle-zstd batch; returns its sequence number. Error(kResourceExhausted)
  // when the send queue is full.
  uint64_t push(std::span<const uint8_t> batch, uint32_t blocks);
  // Queues the EndOfScene; returns its sequence number.
  uint64_t end_scene();
  // The welcome; nullopt when the call ended first or the time ran out.
  std::optional<v1::IngestWelcome> welcome(std::chrono::milliseconds timeout);
  // Waits until everything up to `sequence` is durable; false when the call ended or the time
  // ran out first.
  bool wait_ack(uint64_t sequence, std::chrono::milliseconds timeout);

 protected:
  void on_message(v1::IngestResponse& response) override;
  void on_done(const grpc::Status& status) override;

 private:
  std::unique_ptr<v1::Ingest::Stub> stub_;
  uint64_t sequence_ = 0;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::optional<v1::IngestWelcome> welcome_;
  uint64_t acked_ = 0;
  bool ended_ = false;
};

// Ingests the whole model as scene `scene` of the model server at `target` (batches of 1024
// blocks, then EndOfScene) and waits until it is durable. Error(kUnavailable) when the call is
// not welcomed, or ends or times out before the last acknowledgement.
void ingest_block_model(const std::string& target, const std::string& scene, const BlockModel& model,
                        std::chrono::milliseconds timeout = std::chrono::minutes(10));

}  // namespace slamcast::bench
