#include "slamcast/bench/ingest_source.h"

#include <algorithm>
#include <cstdio>

#include "slamcast/bench/block_source.h"
#include "slamcast/core/error.h"
#include "slamcast/rpc/client.h"

namespace slamcast::bench {

IngestSource::IngestSource() : ClientBidiStream(rpc::QueueLimits{4096, 0}) {}

void IngestSource::open(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene, float voxel_size,
                        const std::string& source_id) {
  v1::IngestRequest hello;
  hello.mutable_hello()->set_scene_id(scene);
  hello.mutable_hello()->set_source_id(source_id);
  hello.mutable_hello()->set_voxel_size(voxel_size);
  hello.mutable_hello()->set_truncation_distance(4 * voxel_size);
  send(std::move(hello));
  stub_ = v1::Ingest::NewStub(channel);
  start([this](grpc::ClientContext* c, grpc::ClientBidiReactor<v1::IngestRequest, v1::IngestResponse>* r) {
    stub_->async()->Stream(c, r);
  });
}

uint64_t IngestSource::push(std::span<const uint8_t> batch, uint32_t blocks) {
  v1::IngestRequest request;
  request.mutable_blocks()->set_sequence(++sequence_);
  auto* b = request.mutable_blocks()->mutable_batch();
  b->set_codec(v1::BLOCK_CODEC_TSDF_SHUFFLE_ZSTD);
  b->set_payload(batch.data(), batch.size());
  b->set_block_count(blocks);
  if (send(std::move(request)) != rpc::SendResult::kQueued) {
    throw Error(ErrorCode::kResourceExhausted, "ingest queue full");
  }
  return sequence_;
}

uint64_t IngestSource::end_scene() {
  v1::IngestRequest request;
  request.mutable_end()->set_sequence(++sequence_);
  if (send(std::move(request)) != rpc::SendResult::kQueued) {
    throw Error(ErrorCode::kResourceExhausted, "ingest queue full");
  }
  return sequence_;
}

std::optional<v1::IngestWelcome> IngestSource::welcome(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return welcome_.has_value() || ended_; });
  return welcome_;
}

bool IngestSource::wait_ack(uint64_t sequence, std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return acked_ >= sequence || ended_; });
  return acked_ >= sequence;
}

void IngestSource::on_message(v1::IngestResponse& response) {
  {
    std::lock_guard lock(mutex_);
    if (response.has_welcome()) {
      welcome_ = response.welcome();
    } else if (response.has_ack()) {
      acked_ = std::max(acked_, response.ack().durable_sequence());
    } else {
      return;
    }
  }
  cv_.notify_all();
}

void IngestSource::on_done(const grpc::Status& status) {
  if (!status.ok()) std::fprintf(stderr, "ingest ended: %s\n", status.error_message().c_str());
  {
    std::lock_guard lock(mutex_);
    ended_ = true;
  }
  cv_.notify_all();
}

void ingest_block_model(const std::string& target, const std::string& scene, const BlockModel& model,
                        std::chrono::milliseconds timeout) {
  rpc::ChannelOptions channel;
  channel.target = target;
  auto source = std::make_shared<IngestSource>();
  source->open(rpc::make_channel(channel), scene, model.voxel_size);
  if (!source->welcome(std::chrono::seconds(30))) throw Error(ErrorCode::kUnavailable, "no ingest welcome");
  for (const EncodedBatch& batch : encode_tsdf_batches(model, 1024, codec::CodecId::kTsdfShuffleZstd, {})) {
    source->push(batch.bytes, batch.blocks);
  }
  const bool durable = source->wait_ack(source->end_scene(), timeout);
  source->writes_done();
  const std::optional<grpc::Status> status = source->wait_for(std::chrono::seconds(10));
  if (!durable) {
    throw Error(ErrorCode::kUnavailable,
                "ingest: the model was not acknowledged" + (status ? ": " + status->error_message() : std::string()));
  }
}

}  // namespace slamcast::bench
