#include "support.h"

#include <prometheus/text_serializer.h>

#include <cstring>
#include <sstream>

#include <grpcpp/create_channel.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/security/credentials.h>

#include "slamcast/mc/convert.h"
#include "slamcast/rpc/happens_before.h"
#include "test_support.h"
#include "slamcast/mc/sdf_sampler.h"

namespace slamcast::test {
namespace {

// gRPC's callback API runs on a process-wide completion queue that is created by the first
// server or channel using it and destroyed with the last; tests create and destroy servers
// many times a second, and gRPC 1.51 can abort while that queue's thread from the last round
// still runs. A channel that made one callback call and lives as long as the process holds
// the queue. All of it is gRPC's (rpc/happens_before.h: GrpcCode).
const bool callback_queue_kept = [] {
  const rpc::GrpcCode grpc;
  static auto* channel = new std::shared_ptr<grpc::Channel>(
      grpc::CreateChannel("127.0.0.1:1", grpc::InsecureChannelCredentials()));
  static grpc::GenericStub stub(*channel);
  static grpc::ClientContext context;
  static grpc::Slice empty("");
  static grpc::ByteBuffer request(&empty, 1), response;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(1));
  stub.UnaryCall(&context, "/keep/Alive", {}, &request, &response, [](grpc::Status) {});
  return true;
}();

}  // namespace

TsdfMap make_model(uint32_t seed, bool extra) {
  mc::SdfScene scene;
  scene.add_sphere({0.5f, 0.5f, 0.45f}, 0.22f, {200, 60, 40});
  scene.add_plane({0, 0, 1}, 0.2f, {90, 90, 100});
  if (extra) scene.add_box({0.8f, 0.8f, 0.3f}, {0.08f, 0.08f, 0.1f}, {40, 160, 60});
  mc::SdfSampling sampling;
  sampling.voxel_size = kVoxel;
  sampling.truncation = kTruncation;
  sampling.min = {0.0f, 0.0f, 0.0f};
  sampling.max = {1.0f, 1.0f, 0.8f};
  sampling.seed = seed;
  TsdfMap out;
  for (auto& [key, block] : mc::sample_sdf_blocks(scene, sampling)) out.emplace(key.packed(), block);
  return out;
}

std::vector<std::vector<uint8_t>> record_batches(const TsdfMap& model, size_t per_batch, codec::CodecId codec) {
  std::vector<std::vector<uint8_t>> batches;
  std::vector<BlockKey> keys;
  std::vector<TsdfBlock> blocks;
  auto flush = [&] {
    if (keys.empty()) return;
    batches.push_back(codec::encode_tsdf_batch(codec, keys, blocks));
    keys.clear();
    blocks.clear();
  };
  for (const auto& [key, block] : model) {
    keys.emplace_back(key);
    blocks.push_back(block);
    if (keys.size() == per_batch) flush();
  }
  flush();
  return batches;
}

McMap convert_model(const TsdfMap& model) {
  McMap out;
  auto lookup = [&](BlockKey k) -> const TsdfBlock* {
    const auto it = model.find(k.packed());
    return it == model.end() ? nullptr : &it->second;
  };
  for (const auto& [key, block] : model) {
    McBlock mc = mc::convert_block(BlockKey(key), lookup);
    if (!mc.empty()) out.emplace(key, mc);
  }
  return out;
}

bool same_bytes(const TsdfBlock& a, const TsdfBlock& b) { return std::memcmp(&a, &b, sizeof(TsdfBlock)) == 0; }
bool same_bytes(const McBlock& a, const McBlock& b) { return std::memcmp(&a, &b, sizeof(McBlock)) == 0; }

namespace {

template <class Map>
std::string diff(const Map& expected, const Map& actual) {
  std::ostringstream out;
  size_t missing = 0, extra = 0, different = 0;
  for (const auto& [key, block] : expected) {
    const auto it = actual.find(key);
    if (it == actual.end()) {
      ++missing;
    } else if (!same_bytes(block, it->second)) {
      ++different;
    }
  }
  for (const auto& [key, block] : actual) extra += expected.count(key) == 0 ? 1 : 0;
  if (missing + extra + different == 0) return "";
  out << expected.size() << " expected, " << actual.size() << " actual: " << missing << " missing, " << extra
      << " unexpected, " << different << " different";
  return out.str();
}

}  // namespace

std::string difference(const McMap& expected, const McMap& actual) { return diff(expected, actual); }
std::string difference(const TsdfMap& expected, const TsdfMap& actual) { return diff(expected, actual); }

model_server::ServerConfig test_config(const std::string& data_dir) {
  model_server::ServerConfig config;
  config.flags.server.listen = "127.0.0.1:0";
  // No /metrics endpoint unless a test asks for one: stopping it takes a second or two.
  config.flags.metrics_listen = "";
  config.flags.server.announce = false;
  config.flags.server.drain_timeout = 2s;
  config.data_dir = data_dir;
  config.snapshot_interval = 0ms;
  config.worker_threads = 2;
  return config;
}

std::shared_ptr<grpc::Channel> channel_to(int port) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  // Own connection per channel, as separate clients have.
  args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  return grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials(), args);
}

// ---- IngestClient ----

void IngestClient::open(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene, const std::string& source, float voxel,
                        float truncation, const std::string& token) {
  if (!token.empty()) context().AddMetadata("authorization", "Bearer " + token);
  v1::IngestRequest hello;
  hello.mutable_hello()->set_scene_id(scene);
  hello.mutable_hello()->set_source_id(source);
  hello.mutable_hello()->set_voxel_size(voxel);
  hello.mutable_hello()->set_truncation_distance(truncation);
  hello.mutable_hello()->set_device_name("test capture");
  ClientBidiStream::send(std::move(hello));
  auto stub = v1::Ingest::NewStub(channel);
  start([&stub](grpc::ClientContext* ctx, grpc::ClientBidiReactor<v1::IngestRequest, v1::IngestResponse>* r) {
    stub->async()->Stream(ctx, r);
  });
}

void IngestClient::open(const std::shared_ptr<grpc::Channel>& channel, const v1::IngestHello& hello) {
  v1::IngestRequest request;
  *request.mutable_hello() = hello;
  ClientBidiStream::send(std::move(request));
  auto stub = v1::Ingest::NewStub(channel);
  start([&stub](grpc::ClientContext* ctx, grpc::ClientBidiReactor<v1::IngestRequest, v1::IngestResponse>* r) {
    stub->async()->Stream(ctx, r);
  });
}

std::optional<v1::IngestWelcome> IngestClient::welcome(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return welcome_.has_value() || ended_; });
  return welcome_;
}

void IngestClient::send(v1::IngestRequest request) {
  if (ClientBidiStream::send(std::move(request)) != rpc::SendResult::kQueued) {
    throw std::runtime_error("ingest send refused");
  }
}

void IngestClient::send_blocks(uint64_t sequence, const std::vector<uint8_t>& batch, codec::CodecId codec,
                               std::optional<uint32_t> block_count) {
  v1::IngestRequest request;
  auto* blocks = request.mutable_blocks();
  blocks->set_sequence(sequence);
  blocks->mutable_batch()->set_codec(static_cast<v1::BlockCodec>(codec));
  blocks->mutable_batch()->set_payload(batch.data(), batch.size());
  uint32_t count = 0;
  try {
    count = codec::read_batch_header(batch, codec::DecodeLimits{65536}).block_count;
  } catch (const Error&) {
  }
  blocks->mutable_batch()->set_block_count(block_count.value_or(count));
  send(std::move(request));
}

void IngestClient::send_removal(uint64_t sequence, uint64_t reset_id, const std::vector<uint64_t>& keys) {
  v1::IngestRequest request;
  request.mutable_removal()->set_sequence(sequence);
  request.mutable_removal()->set_reset_id(reset_id);
  for (uint64_t k : keys) request.mutable_removal()->add_keys(k);
  send(std::move(request));
}

void IngestClient::send_end(uint64_t sequence) {
  v1::IngestRequest request;
  request.mutable_end()->set_sequence(sequence);
  send(std::move(request));
}

void IngestClient::send_clear(uint64_t sequence) {
  v1::IngestRequest request;
  request.mutable_clear()->set_sequence(sequence);
  send(std::move(request));
}

bool IngestClient::wait_ack(uint64_t sequence, std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return acked_ >= sequence || ended_; });
  return acked_ >= sequence;
}

uint64_t IngestClient::acked() {
  std::lock_guard lock(mutex_);
  return acked_;
}

std::optional<v1::ResetRequest> IngestClient::next_reset(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  if (!cv_.wait_for(lock, timeout, [&] { return !resets_.empty() || ended_; }) || resets_.empty()) return std::nullopt;
  auto r = resets_.front();
  resets_.pop_front();
  return r;
}

std::optional<v1::TextureRequest> IngestClient::next_texture_request(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  if (!cv_.wait_for(lock, timeout, [&] { return !textures_.empty() || ended_; }) || textures_.empty()) {
    return std::nullopt;
  }
  auto r = textures_.front();
  textures_.pop_front();
  return r;
}

std::vector<v1::Error> IngestClient::errors() {
  std::lock_guard lock(mutex_);
  return errors_;
}

void IngestClient::on_message(v1::IngestResponse& response) {
  {
    std::lock_guard lock(mutex_);
    switch (response.message_case()) {
      case v1::IngestResponse::kWelcome: welcome_ = response.welcome(); break;
      case v1::IngestResponse::kAck: acked_ = std::max(acked_, response.ack().durable_sequence()); break;
      case v1::IngestResponse::kResetRequest: resets_.push_back(response.reset_request()); break;
      case v1::IngestResponse::kTextureRequest: textures_.push_back(response.texture_request()); break;
      case v1::IngestResponse::kError: errors_.push_back(response.error()); break;
      default: break;
    }
  }
  cv_.notify_all();
}

void IngestClient::on_done(const grpc::Status&) {
  {
    std::lock_guard lock(mutex_);
    ended_ = true;
  }
  cv_.notify_all();
}

std::shared_ptr<IngestClient> ingest(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene,
                                     const std::vector<std::vector<uint8_t>>& batches, uint64_t first_sequence,
                                     const std::string& source) {
  auto client = std::make_shared<IngestClient>();
  client->open(channel, scene, source);
  if (!client->welcome()) throw std::runtime_error("no ingest welcome");
  uint64_t sequence = first_sequence;
  for (const auto& batch : batches) client->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
  if (sequence > first_sequence && !client->wait_ack(sequence - 1)) throw std::runtime_error("ingest not acknowledged");
  return client;
}

// ---- Viewer ----

void Viewer::open(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene, const std::string& session_id,
                  v1::BlockCodec codec, const std::string& name) {
  v1::ExploreRequest hello;
  hello.mutable_hello()->set_scene_id(scene);
  hello.mutable_hello()->set_session_id(session_id);
  hello.mutable_hello()->set_client_name(name);
  hello.mutable_hello()->set_preferred_codec(codec);
  hello.mutable_hello()->set_acknowledged_batch(applied_batch());
  ClientBidiStream::send(std::move(hello));
  auto stub = v1::Explore::NewStub(channel);
  start([&stub](grpc::ClientContext* ctx, grpc::ClientBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* r) {
    stub->async()->Stream(ctx, r);
  });
}

std::optional<v1::Welcome> Viewer::welcome(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return welcome_.has_value() || ended_; });
  return welcome_;
}

void Viewer::send(v1::ExploreRequest request) {
  if (ClientBidiStream::send(std::move(request)) != rpc::SendResult::kQueued) {
    throw std::runtime_error("explore send refused");
  }
}

uint64_t Viewer::send_request(uint32_t max_blocks, v1::RequestStrategy strategy, const v1::ViewFrustum* view) {
  v1::ExploreRequest request;
  uint64_t id;
  {
    std::lock_guard lock(mutex_);
    id = next_request_++;
    request.mutable_block_request()->set_acknowledged_batch(applied_batch_);
  }
  auto* r = request.mutable_block_request();
  r->set_request_id(id);
  r->set_max_blocks(max_blocks);
  r->set_strategy(strategy);
  if (view) *r->mutable_view() = *view;
  send(std::move(request));
  return id;
}

std::optional<v1::ExploreResponse> Viewer::answer(uint64_t id, std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  if (!cv_.wait_for(lock, timeout, [&] { return answers_.count(id) > 0 || ended_; })) return std::nullopt;
  const auto it = answers_.find(id);
  if (it == answers_.end()) return std::nullopt;
  auto out = std::move(it->second);
  answers_.erase(it);
  return out;
}

std::optional<v1::ExploreResponse> Viewer::request(uint32_t max_blocks, v1::RequestStrategy strategy,
                                                   const v1::ViewFrustum* view) {
  return answer(send_request(max_blocks, strategy, view));
}

bool Viewer::sync(uint32_t max_blocks, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    const auto response = request(max_blocks);
    if (!response || !response->has_blocks()) return false;
    if (response->blocks().pending_blocks() == 0) return true;
  }
  return false;
}

McMap Viewer::model() {
  std::lock_guard lock(mutex_);
  return model_;
}

uint64_t Viewer::applied_batch() {
  std::lock_guard lock(mutex_);
  return applied_batch_;
}

size_t Viewer::blocks_received() {
  std::lock_guard lock(mutex_);
  return blocks_;
}

size_t Viewer::removals_received() {
  std::lock_guard lock(mutex_);
  return removals_;
}

std::vector<v1::ExploreResponse> Viewer::others() {
  std::lock_guard lock(mutex_);
  return others_;
}

bool Viewer::ended() {
  std::lock_guard lock(mutex_);
  return ended_;
}

void Viewer::on_message(v1::ExploreResponse& response) {
  {
    std::lock_guard lock(mutex_);
    switch (response.message_case()) {
      case v1::ExploreResponse::kWelcome: welcome_ = response.welcome(); break;
      case v1::ExploreResponse::kBlocks: {
        // Apply as a client must: blocks replace, removed keys delete, in batch order.
        const auto& batch = response.blocks();
        const auto& payload = batch.blocks().payload();
        const auto decoded = codec::decode_mc_batch(
            std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(payload.data()), payload.size()),
            codec::DecodeLimits{65536});
        if (decoded.keys.size() != batch.blocks().block_count()) throw std::runtime_error("block_count mismatch");
        for (size_t i = 0; i < decoded.keys.size(); ++i) model_[decoded.keys[i].packed()] = decoded.blocks[i];
        for (uint64_t key : batch.removed_keys()) model_.erase(key);
        blocks_ += decoded.keys.size();
        removals_ += static_cast<size_t>(batch.removed_keys_size());
        if (batch.batch_sequence() != 0) applied_batch_ = batch.batch_sequence();
        answers_[batch.request_id()] = response;
        break;
      }
      case v1::ExploreResponse::kError:
        if (response.error().request_id() != 0) answers_[response.error().request_id()] = response;
        others_.push_back(response);
        break;
      default: others_.push_back(response); break;
    }
  }
  cv_.notify_all();
}

void Viewer::on_done(const grpc::Status&) {
  {
    std::lock_guard lock(mutex_);
    ended_ = true;
  }
  cv_.notify_all();
}

// ---- Admin ----

McMap export_mc(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene) {
  auto stub = v1::Admin::NewStub(channel);
  grpc::ClientContext context;
  v1::ExportSceneRequest request;
  request.set_scene_id(scene);
  request.set_kind(v1::BLOCK_KIND_MC);
  auto reader = stub->ExportScene(&context, request);
  McMap out;
  v1::BlockBatch batch;
  while (reader->Read(&batch)) {
    const auto decoded = codec::decode_mc_batch(std::span<const uint8_t>(
        reinterpret_cast<const uint8_t*>(batch.payload().data()), batch.payload().size()));
    for (size_t i = 0; i < decoded.keys.size(); ++i) out[decoded.keys[i].packed()] = decoded.blocks[i];
  }
  const auto status = reader->Finish();
  if (!status.ok()) throw std::runtime_error("ExportScene: " + status.error_message());
  return out;
}

TsdfMap export_tsdf(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene) {
  auto stub = v1::Admin::NewStub(channel);
  grpc::ClientContext context;
  v1::ExportSceneRequest request;
  request.set_scene_id(scene);
  request.set_kind(v1::BLOCK_KIND_TSDF);
  auto reader = stub->ExportScene(&context, request);
  TsdfMap out;
  v1::BlockBatch batch;
  while (reader->Read(&batch)) {
    const auto decoded = codec::decode_tsdf_batch(std::span<const uint8_t>(
        reinterpret_cast<const uint8_t*>(batch.payload().data()), batch.payload().size()));
    for (size_t i = 0; i < decoded.keys.size(); ++i) out[decoded.keys[i].packed()] = decoded.blocks[i];
  }
  const auto status = reader->Finish();
  if (!status.ok()) throw std::runtime_error("ExportScene: " + status.error_message());
  return out;
}

grpc::Status get_scene(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene, v1::SceneInfo* info) {
  auto stub = v1::Admin::NewStub(channel);
  grpc::ClientContext context;
  v1::GetSceneRequest request;
  request.set_scene_id(scene);
  return stub->GetScene(&context, request, info);
}

}  // namespace slamcast::test

namespace slamcast::test {

TsdfMap stored_blocks(model_server::ModelServer& server, const std::string& scene) {
  TsdfMap out;
  const auto s = server.scenes().find(scene);
  if (!s) return out;
  s->drain();
  for (BlockKey key : s->tsdf_keys()) {
    TsdfBlock block;
    if (s->copy_tsdf_block(key, block)) out[key.packed()] = block;
  }
  return out;
}

double metric_value(model_server::ModelServer& server, const std::string& name, const std::string& labels) {
  const std::string text = prometheus::TextSerializer().Serialize(server.metrics().registry()->Collect());
  return prometheus_value(text, name, labels).value_or(0);
}

}  // namespace slamcast::test
