#pragma once
// Test support for the model server: TSDF models from analytic scenes and their recorded
// batches, a model server on loopback, and real Ingest / Explore clients that keep what they
// receive (the viewer applies batches to a local model exactly as a client must).

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/channel.h>

#include "slamcast/codec/block_batch.h"
#include "slamcast/core/voxel.h"
#include "slamcast/model_server/server.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/admin.grpc.pb.h"
#include "slamcast/v1/explore.grpc.pb.h"
#include "slamcast/v1/ingest.grpc.pb.h"

namespace slamcast::test {

using namespace std::chrono_literals;

using TsdfMap = std::map<uint64_t, TsdfBlock>;
using McMap = std::map<uint64_t, McBlock>;

inline constexpr float kVoxel = 0.01f;
inline constexpr float kTruncation = 0.04f;

// Blocks of a sphere on a floor plane (about 800 blocks at 1 cm voxels). `seed` changes the
// per-voxel noise (a refinement of the same geometry); `extra` adds a box (new blocks).
TsdfMap make_model(uint32_t seed, bool extra = false);
// The model as TSDF batches of at most `per_batch` blocks ("recorded" ingest traffic).
std::vector<std::vector<uint8_t>> record_batches(const TsdfMap& model, size_t per_batch,
                                                 codec::CodecId codec = codec::CodecId::kTsdfShuffleZstd);
// The MC blocks with a surface that a TSDF model converts to (the independent oracle).
McMap convert_model(const TsdfMap& model);
bool same_bytes(const TsdfBlock& a, const TsdfBlock& b);
bool same_bytes(const McBlock& a, const McBlock& b);
// Describes the first difference of two maps ("" when equal, bit for bit).
std::string difference(const McMap& expected, const McMap& actual);
std::string difference(const TsdfMap& expected, const TsdfMap& actual);

// A model server on 127.0.0.1 with a free port, not announcing it, without /metrics.
model_server::ServerConfig test_config(const std::string& data_dir = "");

std::shared_ptr<grpc::Channel> channel_to(int port);

// ---- Ingest ----

class IngestClient : public rpc::ClientBidiStream<v1::IngestRequest, v1::IngestResponse> {
 public:
  IngestClient() : ClientBidiStream(rpc::QueueLimits{1024, 0}) {}
  // Starts the call and sends the hello; a non-empty token goes along as its bearer token.
  void open(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene, const std::string& source = "capture-1",
            float voxel = kVoxel, float truncation = kTruncation, const std::string& token = "");
  // The same with a hello of the caller's (a handoff, a clearing migration).
  void open(const std::shared_ptr<grpc::Channel>& channel, const v1::IngestHello& hello);
  // The welcome, or nullopt when the call ended first (see wait()).
  std::optional<v1::IngestWelcome> welcome(std::chrono::milliseconds timeout = 10s);
  void send_blocks(uint64_t sequence, const std::vector<uint8_t>& batch, codec::CodecId codec,
                   std::optional<uint32_t> block_count = std::nullopt);
  void send_removal(uint64_t sequence, uint64_t reset_id, const std::vector<uint64_t>& keys);
  void send_end(uint64_t sequence);
  void send_clear(uint64_t sequence);
  void send(v1::IngestRequest request);
  // Waits for an ack of at least `sequence`; false on timeout or when the call ended.
  bool wait_ack(uint64_t sequence, std::chrono::milliseconds timeout = 20s);
  uint64_t acked();
  std::optional<v1::ResetRequest> next_reset(std::chrono::milliseconds timeout = 10s);
  std::optional<v1::TextureRequest> next_texture_request(std::chrono::milliseconds timeout = 10s);
  std::vector<v1::Error> errors();

 protected:
  void on_message(v1::IngestResponse& response) override;
  void on_done(const grpc::Status& status) override;

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::optional<v1::IngestWelcome> welcome_;
  uint64_t acked_ = 0;
  std::deque<v1::ResetRequest> resets_;
  std::deque<v1::TextureRequest> textures_;
  std::vector<v1::Error> errors_;
  bool ended_ = false;
};

// Opens an ingest call, streams `batches` as sequences first_sequence.., waits for every ack.
std::shared_ptr<IngestClient> ingest(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene,
                                     const std::vector<std::vector<uint8_t>>& batches, uint64_t first_sequence = 1,
                                     const std::string& source = "capture-1");

// ---- Explore ----

class Viewer : public rpc::ClientBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  explicit Viewer(McMap model = {}, uint64_t applied_batch = 0)
      : ClientBidiStream(rpc::QueueLimits{256, 0}), model_(std::move(model)), applied_batch_(applied_batch) {}

  void open(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene, const std::string& session_id = "",
            v1::BlockCodec codec = v1::BLOCK_CODEC_UNSPECIFIED, const std::string& name = "viewer");
  std::optional<v1::Welcome> welcome(std::chrono::milliseconds timeout = 10s);

  // Sends a block request (acknowledging the last applied batch); returns its id.
  uint64_t send_request(uint32_t max_blocks, v1::RequestStrategy strategy = v1::REQUEST_STRATEGY_GENERATION_ORDER,
                        const v1::ViewFrustum* view = nullptr);
  // The answer to request `id`: a batch (applied to the model already) or an error.
  std::optional<v1::ExploreResponse> answer(uint64_t id, std::chrono::milliseconds timeout = 10s);
  // send_request + answer.
  std::optional<v1::ExploreResponse> request(uint32_t max_blocks,
                                             v1::RequestStrategy strategy = v1::REQUEST_STRATEGY_GENERATION_ORDER,
                                             const v1::ViewFrustum* view = nullptr);
  // Pulls until a batch reports nothing pending; false on a timeout, an error or a broken call.
  bool sync(uint32_t max_blocks = 256, std::chrono::milliseconds timeout = 20s);
  void send(v1::ExploreRequest request);

  McMap model();
  uint64_t applied_batch();
  size_t blocks_received();
  size_t removals_received();
  std::vector<v1::ExploreResponse> others();  // peers, textures, reset_done, errors
  // Waits until others() holds a message for which pred holds.
  template <class Pred>
  std::optional<v1::ExploreResponse> wait_other(Pred pred, std::chrono::milliseconds timeout = 10s) {
    std::unique_lock lock(mutex_);
    std::optional<v1::ExploreResponse> found;
    cv_.wait_for(lock, timeout, [&] {
      for (const auto& m : others_) {
        if (pred(m)) {
          found = m;
          return true;
        }
      }
      return ended_;
    });
    return found;
  }
  bool ended();

 protected:
  void on_message(v1::ExploreResponse& response) override;
  void on_done(const grpc::Status& status) override;

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  McMap model_;
  uint64_t applied_batch_ = 0;
  uint64_t next_request_ = 1;
  std::optional<v1::Welcome> welcome_;
  std::map<uint64_t, v1::ExploreResponse> answers_;
  std::vector<v1::ExploreResponse> others_;
  size_t blocks_ = 0;
  size_t removals_ = 0;
  bool ended_ = false;
};

// The scene's TSDF blocks as the server holds them (in-process; empty when it holds none).
TsdfMap stored_blocks(model_server::ModelServer& server, const std::string& scene);
// A metric of the server's registry (in-process; 0 when absent).
double metric_value(model_server::ModelServer& server, const std::string& name, const std::string& labels = "");

// ---- Admin ----

McMap export_mc(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene);
TsdfMap export_tsdf(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene);
grpc::Status get_scene(const std::shared_ptr<grpc::Channel>& channel, const std::string& scene, v1::SceneInfo* info);

// Polls `condition` until it holds or `timeout` passes.
template <class Condition>
bool eventually(Condition condition, std::chrono::milliseconds timeout = 10s) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (condition()) return true;
    std::this_thread::sleep_for(10ms);
  }
  return condition();
}

}  // namespace slamcast::test
