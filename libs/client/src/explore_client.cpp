#include "slamcast/client/explore_client.h"

#include <atomic>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <span>
#include <thread>

#include <spdlog/spdlog.h>

#include "slamcast/codec/frame_codec.h"
#include "slamcast/rpc/proto_convert.h"
#include "slamcast/rpc/scene_id.h"
#include "slamcast/rpc/status.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/explore.grpc.pb.h"

namespace slamcast::client {
namespace {

using Clock = std::chrono::steady_clock;
using rpc::to_proto;

// A field the server relays from another peer: absent, or malformed (logged), leaves it empty
// rather than failing the whole update.
template <typename Convert>
auto checked_or_empty(bool present, Convert convert) -> std::optional<decltype(convert())> {
  if (!present) return std::nullopt;
  try {
    return convert();
  } catch (const Error& e) {
    spdlog::warn("explore client: ignoring a peer's {}", e.what());
    return std::nullopt;
  }
}

v1::RequestStrategy to_proto(Strategy strategy) {
  switch (strategy) {
    case Strategy::kGenerationOrder: return v1::REQUEST_STRATEGY_GENERATION_ORDER;
    case Strategy::kVisibleFirst: return v1::REQUEST_STRATEGY_VISIBLE_FIRST;
    case Strategy::kRandom: return v1::REQUEST_STRATEGY_RANDOM;
  }
  return v1::REQUEST_STRATEGY_GENERATION_ORDER;
}

// Statuses that a retry cannot fix end the client; the rest (broken connections, restarts,
// drains, overload) are retried.
bool is_fatal(grpc::StatusCode code, bool wait_for_scene) {
  switch (code) {
    case grpc::StatusCode::UNAUTHENTICATED:
    case grpc::StatusCode::PERMISSION_DENIED:
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::ABORTED:  // another call took the session over
    case grpc::StatusCode::UNIMPLEMENTED:
    case grpc::StatusCode::OUT_OF_RANGE: return true;
    case grpc::StatusCode::NOT_FOUND: return !wait_for_scene;
    default: return false;
  }
}

Error fatal_error(const grpc::Status& status, const std::string& scene, const std::string& target) {
  const std::string& message = status.error_message();
  switch (status.error_code()) {
    case grpc::StatusCode::UNAUTHENTICATED:
      return Error(ErrorCode::kUnauthenticated, "not authenticated by " + target + ": " + message);
    case grpc::StatusCode::PERMISSION_DENIED:
      return Error(ErrorCode::kPermissionDenied, "no permission for scene '" + scene + "': " + message);
    case grpc::StatusCode::NOT_FOUND:
      return Error(ErrorCode::kNotFound, "scene '" + scene + "' not found at " + target + ": " + message);
    case grpc::StatusCode::ABORTED:
      return Error(ErrorCode::kFailedPrecondition, "the session was taken over by another client: " + message);
    default: break;
  }
  return Error(rpc::to_error_code(status.error_code()), message);
}

// State files: "SCVS" | u32 version 1 | u32 session id bytes | session id | u64 applied batch |
// f32 voxel size | u64 batch bytes | an mc-compact block batch of the local model.
constexpr char kStateMagic[4] = {'S', 'C', 'V', 'S'};
constexpr uint32_t kStateVersion = 1;

template <class T>
void put(std::string& out, T value) {
  out.append(reinterpret_cast<const char*>(&value), sizeof value);
}

template <class T>
T take(const std::string& in, size_t& at, const std::string& file) {
  T value;
  if (in.size() - at < sizeof value) throw_error(ErrorCode::kInvalidArgument, "state file " + file + " is truncated");
  std::memcpy(&value, in.data() + at, sizeof value);
  at += sizeof value;
  return value;
}

struct SavedState {
  std::string session_id;
  uint64_t applied_batch = 0;
  float voxel_size = 0;
  codec::McBatch model;
};

SavedState read_state(const std::filesystem::path& path) {
  const std::string file = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in) throw_error(ErrorCode::kInvalidArgument, "cannot read state file " + file);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (bytes.size() < 8 || std::memcmp(bytes.data(), kStateMagic, 4) != 0) {
    throw_error(ErrorCode::kInvalidArgument, "state file " + file + " is not a slamcast viewer state");
  }
  size_t at = 4;
  if (take<uint32_t>(bytes, at, file) != kStateVersion) {
    throw_error(ErrorCode::kInvalidArgument, "state file " + file + " has an unknown version");
  }
  SavedState state;
  const auto id_bytes = take<uint32_t>(bytes, at, file);
  if (id_bytes > 64 || bytes.size() - at < id_bytes) throw_error(ErrorCode::kInvalidArgument, "state file " + file + " is corrupt");
  state.session_id = bytes.substr(at, id_bytes);
  at += id_bytes;
  state.applied_batch = take<uint64_t>(bytes, at, file);
  state.voxel_size = take<float>(bytes, at, file);
  const auto batch_bytes = take<uint64_t>(bytes, at, file);
  if (!(state.voxel_size > 0) || batch_bytes != bytes.size() - at) {
    throw_error(ErrorCode::kInvalidArgument, "state file " + file + " is corrupt");
  }
  try {
    const std::span<const uint8_t> batch(reinterpret_cast<const uint8_t*>(bytes.data()) + at, batch_bytes);
    state.model = codec::decode_mc_batch(batch, codec::DecodeLimits{1u << 24});
  } catch (const Error& e) {
    throw_error(ErrorCode::kInvalidArgument, "state file " + file + ": " + e.what());
  }
  return state;
}

template <class T>
std::future<T> failed_future(ErrorCode code, const std::string& message) {
  std::promise<T> promise;
  promise.set_exception(std::make_exception_ptr(Error(code, message)));
  return promise.get_future();
}

}  // namespace

struct ExploreClient::Impl {
  // Counts the calls alive. As the first base of Call it is destroyed last, after the call's
  // ClientContext: the Impl (and its channel) outlive every call, so the channel's last
  // reference never goes on a gRPC callback thread (gRPC 1.51 aborts when the callback queue is
  // shut down from one of its own callbacks).
  struct CallCounter {
    explicit CallCounter(Impl* impl) : owner(impl) {
      std::lock_guard lock(owner->calls_mutex);
      ++owner->live_calls;
    }
    ~CallCounter() {
      std::lock_guard lock(owner->calls_mutex);
      --owner->live_calls;
      owner->calls_cv.notify_all();  // under the lock: the owner may go right after
    }
    Impl* owner;
  };

  class Call : private CallCounter, public rpc::ClientBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
   public:
    Call(Impl* impl, uint64_t generation)
        : CallCounter(impl), ClientBidiStream(rpc::QueueLimits{64, 0}), impl_(impl), generation_(generation) {}

   protected:
    void on_message(v1::ExploreResponse& response) override { impl_->on_response(generation_, response); }
    void on_done(const grpc::Status& status) override { impl_->on_call_done(generation_, status); }

   private:
    Impl* impl_;
    uint64_t generation_;
  };

  struct QueuedBatch {
    uint64_t generation;
    v1::McBlockBatch batch;
  };

  explicit Impl(ExploreOptions o) : options(std::move(o)), rate(options.rate) {
    rpc::require_valid_scene_id(options.scene);
    require(!options.channel.target.empty(), ErrorCode::kInvalidArgument, "explore client: empty target");
    require(options.meshing_threads >= 1, ErrorCode::kInvalidArgument, "explore client: need a meshing thread");
    require(options.pose_rate_hz > 0, ErrorCode::kInvalidArgument, "explore client: pose rate must be positive");
    if (options.codec) {
      require(codec::voxel_kind(*options.codec) == codec::VoxelKind::kMc, ErrorCode::kInvalidArgument,
              "explore client: the codec must be an MC codec (mc-compact or mc-zstd)");
    }
    session_id = options.session_id;
    applied_batch_atomic.store(options.acknowledged_batch);
  }

  ~Impl() {
    std::unique_lock lock(calls_mutex);
    calls_cv.wait_for(lock, std::chrono::seconds(10), [&] { return live_calls == 0; });
  }

  // ---- gRPC reactions (never block) ----

  void on_response(uint64_t generation, v1::ExploreResponse& response) {
    switch (response.message_case()) {
      case v1::ExploreResponse::kWelcome: on_welcome(generation, response.welcome()); break;
      case v1::ExploreResponse::kBlocks: on_batch(generation, response); break;
      case v1::ExploreResponse::kPeers: on_peers(response.peers()); break;
      case v1::ExploreResponse::kTexture: on_texture(response.texture()); break;
      case v1::ExploreResponse::kResetDone: {
        std::optional<std::promise<uint32_t>> promise;
        {
          std::lock_guard lock(mutex);
          auto it = resets.find(response.reset_done().request_id());
          if (it != resets.end()) {
            promise = std::move(it->second);
            resets.erase(it);
          }
        }
        if (promise) promise->set_value(response.reset_done().removed_blocks());
        break;
      }
      case v1::ExploreResponse::kError: on_error(generation, response.error()); break;
      default: break;
    }
    cv.notify_all();
  }

  void on_welcome(uint64_t generation, const v1::Welcome& welcome) {
    std::lock_guard lock(mutex);
    if (generation != call_generation) return;
    welcomed = true;
    ++status.connects;
    status.connected = true;
    status.resumed = welcome.resumed();
    status.peer_id = welcome.peer_id();
    status.voxel_size = welcome.voxel_size();
    status.model_blocks = welcome.model_blocks();
    status.pending_blocks = welcome.pending_blocks();
    status.capture_active = welcome.capture_active();
    server_complete = false;
    if (!welcome.resumed()) {
      // A fresh session: its stream set holds the whole model, so the local one starts over
      // (nothing of the previous call is still being decoded: the loop waited for that).
      if (!session_id.empty() || store.block_count() > 0) ++status.fresh_starts;
      store.reset(welcome.voxel_size() > 0 ? welcome.voxel_size() : store.voxel_size());
      applied_batch_atomic.store(0);
    } else if (welcome.voxel_size() > 0 && welcome.voxel_size() != store.voxel_size() && store.block_count() == 0) {
      store.reset(welcome.voxel_size());
    }
    session_id = welcome.session_id();
    status.session_id = session_id;
    rate.set_server_limits(welcome.limits().max_blocks_per_request(), welcome.limits().max_requests_per_second());
    max_batch_blocks = std::max<uint32_t>(welcome.limits().max_blocks_per_request(), codec::kDefaultMaxBlocks);
    outstanding.clear();
    pose_dirty = pose.has_value();
  }

  void on_batch(uint64_t generation, v1::ExploreResponse& response) {
    v1::McBlockBatch& batch = *response.mutable_blocks();
    const size_t bytes = response.ByteSizeLong();
    {
      std::lock_guard lock(mutex);
      if (generation != call_generation) return;
      outstanding.erase(batch.request_id());
      ++status.batches;
      status.bytes_received += bytes;
      status.blocks_received += batch.blocks().block_count();
      status.removals_received += static_cast<uint64_t>(batch.removed_keys_size());
      status.pending_blocks = batch.pending_blocks();
      status.model_blocks = batch.model_blocks();
      status.capture_active = batch.capture_active();
      server_complete = batch.complete();
      rate.on_answer(batch.blocks().block_count(), batch.pending_blocks(), backlog());
    }
    if (batch.blocks().block_count() == 0 && batch.removed_keys_size() == 0) return;
    {
      std::lock_guard lock(decode_mutex);
      decode_blocks += batch.blocks().block_count() + static_cast<size_t>(batch.removed_keys_size());
      decode_blocks_atomic.store(decode_blocks);
      decode_queue.push_back(QueuedBatch{generation, std::move(batch)});
    }
    decode_cv.notify_one();
  }

  void on_peers(const v1::PeerPoses& message) {
    std::vector<Peer> list;
    std::optional<Peer> camera;
    for (const v1::Peer& p : message.peers()) {
      Peer peer;
      peer.id = p.peer_id();
      peer.kind = p.kind() == v1::PEER_KIND_CAPTURE_CAMERA ? Peer::Kind::kCaptureCamera : Peer::Kind::kViewer;
      peer.name = p.name();
      peer.pose = checked_or_empty(p.has_pose(), [&] { return rpc::to_pose(p.pose(), "peer.pose"); });
      peer.intrinsics =
          checked_or_empty(p.has_intrinsics(), [&] { return rpc::to_intrinsics(p.intrinsics(), "peer.intrinsics"); });
      peer.timestamp = p.timestamp();
      peer.live = p.live();
      // The last capture camera is remembered only with a pose: it is a place to look from.
      if (peer.kind == Peer::Kind::kCaptureCamera && peer.pose) camera = peer;
      list.push_back(std::move(peer));
    }
    std::lock_guard lock(mutex);
    peers = std::move(list);
    if (camera) capture_camera = std::move(camera);
  }

  void on_texture(const v1::TextureImage& image) {
    std::optional<std::promise<Texture>> promise;
    {
      std::lock_guard lock(mutex);
      auto it = textures.find(image.request_id());
      if (it == textures.end()) return;
      promise = std::move(it->second);
      textures.erase(it);
    }
    try {
      const auto& data = image.image().data();
      const auto codec = image.image().codec() == v1::COLOR_CODEC_JPEG ? codec::ColourCodec::kJpeg : codec::ColourCodec::kRaw;
      require(image.image().codec() == v1::COLOR_CODEC_JPEG || image.image().codec() == v1::COLOR_CODEC_RAW_RGB8,
              ErrorCode::kInvalidArgument, "texture: unknown colour codec");
      codec::ColourImage decoded =
          codec::decode_colour(std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(data.data()), data.size()), codec);
      Texture texture;
      texture.width = decoded.width;
      texture.height = decoded.height;
      texture.rgb = std::move(decoded.rgb);
      require(image.has_intrinsics() && image.has_pose(), ErrorCode::kInvalidArgument,
              "texture: the image comes without intrinsics or pose");
      texture.intrinsics = rpc::to_intrinsics(image.intrinsics(), "texture.intrinsics");
      texture.pose = rpc::to_pose(image.pose(), "texture.pose");
      texture.timestamp = image.timestamp();
      promise->set_value(std::move(texture));
    } catch (...) {
      promise->set_exception(std::current_exception());
    }
  }

  void on_error(uint64_t generation, const v1::Error& error) {
    const auto code = static_cast<grpc::StatusCode>(error.code());
    const Error as_error(rpc::to_error_code(code), error.message());
    std::optional<std::promise<Texture>> texture;
    std::optional<std::promise<uint32_t>> reset;
    {
      std::lock_guard lock(mutex);
      if (generation != call_generation) return;
      const uint64_t id = error.request_id();
      if (auto it = textures.find(id); id != 0 && it != textures.end()) {
        texture = std::move(it->second);
        textures.erase(it);
      } else if (auto r = resets.find(id); id != 0 && r != resets.end()) {
        reset = std::move(r->second);
        resets.erase(r);
      } else {
        if (outstanding.erase(id) > 0 && code == grpc::StatusCode::RESOURCE_EXHAUSTED) rate.on_refused();
        status.last_error = error.message();
        spdlog::debug("explore: server error {}: {}", error.code(), error.message());
      }
    }
    if (texture) texture->set_exception(std::make_exception_ptr(as_error));
    if (reset) reset->set_exception(std::make_exception_ptr(as_error));
  }

  void on_call_done(uint64_t generation, const grpc::Status& done_status) {
    {
      std::lock_guard lock(mutex);
      if (generation != call_generation) return;
      call_done = true;
      call_status = done_status;
    }
    cv.notify_all();
  }

  // ---- state helpers (mutex held) ----

  size_t backlog() const { return decode_blocks_atomic.load() + store.unmeshed(); }

  bool complete_locked() const {
    if (!server_complete || !welcomed) return false;
    std::lock_guard decode_lock(decode_mutex);
    return decode_queue.empty() && !decoding && store.unmeshed() == 0;
  }

  void fail_promises_locked(const std::string& why) {
    for (auto& [id, promise] : textures) promise.set_exception(std::make_exception_ptr(Error(ErrorCode::kUnavailable, why)));
    for (auto& [id, promise] : resets) promise.set_exception(std::make_exception_ptr(Error(ErrorCode::kUnavailable, why)));
    textures.clear();
    resets.clear();
  }

  // ---- the decoding thread ----

  void decode_loop() {
    for (;;) {
      QueuedBatch item;
      {
        std::unique_lock lock(decode_mutex);
        decode_cv.wait(lock, [&] { return stopping_threads || !decode_queue.empty(); });
        if (decode_queue.empty()) return;
        item = std::move(decode_queue.front());
        decode_queue.pop_front();
        decoding = true;
      }
      const size_t count = item.batch.blocks().block_count() + static_cast<size_t>(item.batch.removed_keys_size());
      if (item.generation != poisoned_generation) {
        try {
          const auto& payload = item.batch.blocks().payload();
          codec::McBatch decoded;
          if (item.batch.blocks().block_count() > 0 || !payload.empty()) {
            decoded = codec::decode_mc_batch(
                std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(payload.data()), payload.size()),
                codec::DecodeLimits{max_batch_blocks.load()});
            require(decoded.keys.size() == item.batch.blocks().block_count(), ErrorCode::kInvalidArgument,
                    "batch block_count disagrees with its payload");
          }
          const auto& removed = item.batch.removed_keys();
          std::lock_guard apply_lock(apply_mutex);  // model and acknowledgement change together
          store.apply(decoded.keys, decoded.blocks, std::span<const uint64_t>(removed.data(), removed.size()));
          if (item.batch.batch_sequence() != 0) applied_batch_atomic.store(item.batch.batch_sequence());
        } catch (const std::exception& e) {
          // Never acknowledged: after a reconnect the server sends these blocks again. Later
          // batches of the call must not be applied (acknowledging them would skip this one).
          poisoned_generation = item.generation;
          spdlog::warn("explore: dropping the connection after a batch that does not decode: {}", e.what());
          std::shared_ptr<Call> broken;
          {
            std::lock_guard lock(mutex);
            status.last_error = std::string("undecodable batch: ") + e.what();
            if (item.generation == call_generation) broken = call;
          }
          if (broken) broken->cancel();
        }
      }
      {
        std::lock_guard lock(decode_mutex);
        decode_blocks -= count;
        decode_blocks_atomic.store(decode_blocks);
        decoding = false;
      }
      decode_idle_cv.notify_all();
      mesh_epoch.fetch_add(1);
      mesh_cv.notify_all();
      cv.notify_all();
    }
  }

  void wait_decoded() {
    std::unique_lock lock(decode_mutex);
    decode_idle_cv.wait(lock, [&] { return stopping_threads || (decode_queue.empty() && !decoding); });
  }

  // ---- the meshing pool ----

  void mesh_loop() {
    uint64_t seen = mesh_epoch.load();
    for (;;) {
      if (store.mesh_pending(64) > 0) {
        cv.notify_all();
        continue;
      }
      std::unique_lock lock(mesh_mutex);
      mesh_cv.wait_for(lock, std::chrono::milliseconds(50), [&] { return stopping_threads || mesh_epoch.load() != seen; });
      if (stopping_threads) return;
      seen = mesh_epoch.load();
    }
  }

  // ---- the request loop ----

  // Makes the next call with its hello queued; the caller starts it outside the lock (a
  // reaction could run inline and take the lock).
  std::shared_ptr<Call> open_call_locked() {
    ++call_generation;
    call = std::make_shared<Call>(this, call_generation);
    call_done = false;
    welcomed = false;
    call_opened = Clock::now();
    v1::ExploreRequest hello;
    auto* h = hello.mutable_hello();
    h->set_scene_id(options.scene);
    h->set_session_id(session_id);
    h->set_client_name(options.client_name);
    if (options.codec) h->set_preferred_codec(static_cast<v1::BlockCodec>(*options.codec));
    h->set_acknowledged_batch(session_id.empty() ? 0 : applied_batch_atomic.load());
    call->send(std::move(hello));
    return call;
  }

  void start_call(const std::shared_ptr<Call>& next) {
    auto* stub_ptr = stub.get();
    next->start([stub_ptr](grpc::ClientContext* ctx, grpc::ClientBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* r) {
      stub_ptr->async()->Stream(ctx, r);
    });
  }

  void send_block_request(const std::shared_ptr<Call>& target, uint64_t id, uint32_t blocks,
                          const std::optional<v1::ViewFrustum>& view) {
    v1::ExploreRequest request;
    auto* r = request.mutable_block_request();
    r->set_request_id(id);
    r->set_max_blocks(blocks);
    r->set_acknowledged_batch(applied_batch_atomic.load());
    if (options.strategy == Strategy::kVisibleFirst && view) {
      r->set_strategy(v1::REQUEST_STRATEGY_VISIBLE_FIRST);
      *r->mutable_view() = *view;
    } else {
      r->set_strategy(options.strategy == Strategy::kVisibleFirst ? v1::REQUEST_STRATEGY_GENERATION_ORDER
                                                                  : to_proto(options.strategy));
    }
    if (target->send(std::move(request)) != rpc::SendResult::kQueued) {
      std::lock_guard lock(mutex);
      outstanding.erase(id);
    }
  }

  void run() {
    rpc::Backoff backoff(options.backoff);
    const auto started_at = Clock::now();
    bool cancelled_for_pause = false;
    std::unique_lock lock(mutex);
    while (!stopping) {
      const auto now = Clock::now();
      if (!call) {
        if (paused) {
          cv.wait(lock, [&] { return stopping || !paused; });
          continue;
        }
        lock.unlock();
        wait_decoded();
        lock.lock();
        if (stopping) break;
        auto next = open_call_locked();
        lock.unlock();
        start_call(next);
        lock.lock();
        continue;
      }
      if (call_done) {
        const grpc::Status ended = call_status;
        std::shared_ptr<Call> finished = std::move(call);
        call.reset();
        status.connected = false;
        welcomed = false;
        outstanding.clear();
        fail_promises_locked("connection lost: " + ended.error_message());
        lock.unlock();
        finished->wait();
        lock.lock();
        if (cancelled_for_pause) {
          cancelled_for_pause = false;
          continue;
        }
        if (!ended.ok() && is_fatal(ended.error_code(), options.wait_for_scene)) {
          failure = fatal_error(ended, options.scene, options.channel.target);
          break;
        }
        status.last_error = ended.ok() ? "server ended the call" : ended.error_message();
        if (status.connects == 0 && now - started_at > options.start_timeout) {
          failure = Error(ErrorCode::kUnavailable, "no welcome from " + options.channel.target + " within " +
                                                       std::to_string(options.start_timeout.count()) +
                                                       " ms; last error: " + status.last_error);
          break;
        }
        const auto delay = backoff.next();
        spdlog::debug("explore: call ended ({}), reconnecting in {} ms", status.last_error, delay.count());
        cv.wait_for(lock, delay, [&] { return stopping; });
        continue;
      }
      if (paused) {
        if (!cancelled_for_pause) {
          cancelled_for_pause = true;
          auto current = call;
          lock.unlock();
          current->cancel();
          lock.lock();
        }
        cv.wait_for(lock, std::chrono::milliseconds(100), [&] { return stopping || call_done; });
        continue;
      }
      if (!welcomed) {
        const auto deadline = call_opened + options.welcome_timeout;
        if (now >= deadline) {
          auto current = call;
          lock.unlock();
          current->cancel();
          lock.lock();
          cv.wait_for(lock, std::chrono::milliseconds(100), [&] { return stopping || call_done; });
        } else {
          cv.wait_until(lock, deadline, [&] { return stopping || welcomed || call_done || paused; });
        }
        continue;
      }
      backoff.reset();
      // Requests at the controller's rate and size, own poses at pose_rate_hz.
      const size_t local_backlog = backlog();
      auto wake = now + std::chrono::milliseconds(100);
      if (rate.may_send(now, outstanding.size(), local_backlog)) {
        const uint64_t id = next_request_id++;
        const uint32_t blocks = rate.on_sent(now);
        outstanding.insert(id);
        std::optional<v1::ViewFrustum> frustum = view;
        auto current = call;
        lock.unlock();
        send_block_request(current, id, blocks, frustum);
        lock.lock();
        continue;
      }
      if (outstanding.size() < options.rate.max_in_flight && rate.next_send() > now) wake = std::min(wake, rate.next_send());
      if (pose_dirty) {
        if (now >= next_pose) {
          v1::ExploreRequest request;
          *request.mutable_pose() = *pose;
          pose_dirty = false;
          next_pose = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / options.pose_rate_hz));
          auto current = call;
          lock.unlock();
          current->send(std::move(request));
          lock.lock();
          continue;
        }
        wake = std::min(wake, next_pose);
      }
      cv.wait_until(lock, wake);
    }
    // Leaving: half-close so the server ends the call (the session stays resumable).
    std::shared_ptr<Call> last = std::move(call);
    call.reset();
    status.connected = false;
    fail_promises_locked("client stopped");
    lock.unlock();
    if (last) {
      last->writes_done();
      if (!last->wait_for(std::chrono::seconds(2))) last->cancel();
      last->wait();
    }
    cv.notify_all();
  }

  ExploreOptions options;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::Explore::Stub> stub;
  ModelStore store;

  mutable std::mutex mutex;
  std::condition_variable cv;
  RateController rate;
  ClientStatus status;
  std::optional<Error> failure;
  bool stopping = false;
  bool paused = false;
  bool started = false;
  std::shared_ptr<Call> call;
  uint64_t call_generation = 0;
  bool call_done = false;
  grpc::Status call_status;
  bool welcomed = false;
  Clock::time_point call_opened;
  bool server_complete = false;
  std::string session_id;
  std::set<uint64_t> outstanding;  // block request ids without an answer
  uint64_t next_request_id = 1;
  std::optional<v1::ViewerPose> pose;
  std::optional<v1::ViewFrustum> view;
  bool pose_dirty = false;
  Clock::time_point next_pose{};
  std::vector<Peer> peers;
  std::optional<Peer> capture_camera;
  std::map<uint64_t, std::promise<Texture>> textures;
  std::map<uint64_t, std::promise<uint32_t>> resets;

  mutable std::mutex decode_mutex;
  std::condition_variable decode_cv;
  std::condition_variable decode_idle_cv;
  std::deque<QueuedBatch> decode_queue;
  size_t decode_blocks = 0;
  std::atomic<size_t> decode_blocks_atomic{0};
  bool decoding = false;
  uint64_t poisoned_generation = 0;  // decoding thread only
  std::atomic<uint64_t> applied_batch_atomic{0};
  std::atomic<uint32_t> max_batch_blocks{codec::kDefaultMaxBlocks};

  std::mutex mesh_mutex;
  std::condition_variable mesh_cv;
  std::atomic<uint64_t> mesh_epoch{0};
  std::atomic<bool> stopping_threads{false};

  mutable std::mutex apply_mutex;
  std::mutex calls_mutex;
  std::condition_variable calls_cv;
  size_t live_calls = 0;

  std::thread control_thread;
  std::thread decode_thread;
  std::vector<std::thread> mesh_threads;
};

ExploreClient::ExploreClient(ExploreOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {}

ExploreClient::~ExploreClient() { stop(); }

void ExploreClient::start() {
  Impl& m = *impl_;
  {
    std::lock_guard lock(m.mutex);
    require(!m.started, ErrorCode::kFailedPrecondition, "explore client: already started");
    m.started = true;
  }
  if (!m.options.state_file.empty() && std::filesystem::exists(m.options.state_file)) {
    SavedState state = read_state(m.options.state_file);
    require(m.options.session_id.empty() || m.options.session_id == state.session_id, ErrorCode::kInvalidArgument,
            "the state file belongs to another session than ExploreOptions::session_id");
    m.session_id = state.session_id;
    m.applied_batch_atomic.store(state.applied_batch);
    m.store.reset(state.voxel_size);
    m.store.apply(state.model.keys, state.model.blocks, {});
  }
  m.channel = rpc::make_channel(m.options.channel);
  m.stub = v1::Explore::NewStub(m.channel);
  m.decode_thread = std::thread([&m] { m.decode_loop(); });
  for (size_t i = 0; i < m.options.meshing_threads; ++i) m.mesh_threads.emplace_back([&m] { m.mesh_loop(); });
  m.control_thread = std::thread([&m] { m.run(); });
  std::unique_lock lock(m.mutex);
  m.cv.wait(lock, [&] { return m.status.connects > 0 || m.failure.has_value(); });
  if (m.failure) {
    const Error error = *m.failure;
    lock.unlock();
    stop();
    throw error;
  }
}

void ExploreClient::stop() {
  Impl& m = *impl_;
  {
    std::lock_guard lock(m.mutex);
    m.stopping = true;
  }
  m.cv.notify_all();
  if (m.control_thread.joinable()) m.control_thread.join();
  {
    std::lock_guard lock(m.decode_mutex);
    m.stopping_threads = true;
  }
  m.decode_cv.notify_all();
  m.decode_idle_cv.notify_all();
  if (m.decode_thread.joinable()) m.decode_thread.join();
  {
    std::lock_guard lock(m.mesh_mutex);
  }
  m.mesh_cv.notify_all();
  for (auto& t : m.mesh_threads) {
    if (t.joinable()) t.join();
  }
  m.mesh_threads.clear();
}

void ExploreClient::pause() {
  {
    std::lock_guard lock(impl_->mutex);
    impl_->paused = true;
  }
  impl_->cv.notify_all();
}

void ExploreClient::resume() {
  {
    std::lock_guard lock(impl_->mutex);
    impl_->paused = false;
  }
  impl_->cv.notify_all();
}

bool ExploreClient::wait_until(const std::function<bool(const ClientStatus&)>& pred, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    const ClientStatus now = status();
    if (auto f = failure()) throw *f;
    if (pred(now)) return true;
    std::unique_lock lock(impl_->mutex);
    if (Clock::now() >= deadline) return false;
    // Wake-ups come from answers and meshing; the poll bounds a missed one.
    impl_->cv.wait_until(lock, std::min(deadline, Clock::now() + std::chrono::milliseconds(20)));
  }
}

bool ExploreClient::wait_complete(std::chrono::milliseconds timeout) {
  return wait_until([](const ClientStatus& s) { return s.complete; }, timeout);
}

ClientStatus ExploreClient::status() const {
  const Impl& m = *impl_;
  std::lock_guard lock(m.mutex);
  ClientStatus out = m.status;
  out.applied_batch = m.applied_batch_atomic.load();
  out.local_blocks = m.store.block_count();
  out.backlog_blocks = m.backlog();
  out.request_rate_hz = m.rate.idle() ? std::min(m.options.rate.idle_rate_hz, m.rate.rate_hz()) : m.rate.rate_hz();
  out.request_blocks = m.rate.blocks();
  out.complete = m.complete_locked();
  return out;
}

std::optional<Error> ExploreClient::failure() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->failure;
}

uint64_t ExploreClient::applied_batch() const { return impl_->applied_batch_atomic.load(); }

void ExploreClient::save_state(const std::filesystem::path& file) const {
  const Impl& m = *impl_;
  std::string session;
  {
    std::lock_guard lock(m.mutex);
    session = m.session_id;
  }
  require(!session.empty(), ErrorCode::kFailedPrecondition, "save_state: no session yet (start() first)");
  std::map<uint64_t, McBlock> blocks;
  uint64_t applied = 0;
  float voxel_size = 0;
  {
    std::lock_guard lock(m.apply_mutex);
    blocks = m.store.blocks();
    applied = m.applied_batch_atomic.load();
    voxel_size = m.store.voxel_size();
  }
  std::vector<BlockKey> keys;
  std::vector<McBlock> values;
  keys.reserve(blocks.size());
  values.reserve(blocks.size());
  for (const auto& [k, b] : blocks) {
    keys.emplace_back(k);
    values.push_back(b);
  }
  const std::vector<uint8_t> batch = codec::encode_mc_batch(codec::CodecId::kMcCompact, keys, values);
  std::string out(kStateMagic, 4);
  put(out, kStateVersion);
  put(out, static_cast<uint32_t>(session.size()));
  out += session;
  put(out, applied);
  put(out, voxel_size);
  put(out, static_cast<uint64_t>(batch.size()));
  out.append(reinterpret_cast<const char*>(batch.data()), batch.size());
  // Write then rename: a crash leaves the old state or the new one, never half of one.
  std::filesystem::path temporary = file;
  temporary += ".tmp";
  {
    std::ofstream f(temporary, std::ios::binary | std::ios::trunc);
    f.write(out.data(), static_cast<std::streamsize>(out.size()));
    f.flush();
    if (!f) throw_error(ErrorCode::kUnavailable, "cannot write state file " + temporary.string());
  }
  std::error_code error;
  std::filesystem::rename(temporary, file, error);
  if (error) throw_error(ErrorCode::kUnavailable, "cannot write state file " + file.string() + ": " + error.message());
}

ModelStore& ExploreClient::model() { return impl_->store; }
const ModelStore& ExploreClient::model() const { return impl_->store; }

void ExploreClient::set_pose(const Pose& pose, std::optional<Intrinsics> intrinsics, float near, float far) {
  v1::ViewerPose message;
  to_proto(pose, *message.mutable_pose());
  if (intrinsics) to_proto(*intrinsics, *message.mutable_intrinsics());
  message.set_timestamp(std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count());
  std::lock_guard lock(impl_->mutex);
  impl_->pose = std::move(message);
  impl_->pose_dirty = true;
  if (intrinsics && intrinsics->valid() && far > near && near >= 0) {
    v1::ViewFrustum frustum;
    to_proto(*intrinsics, *frustum.mutable_intrinsics());
    to_proto(pose, *frustum.mutable_pose());
    frustum.set_near(near);
    frustum.set_far(far);
    impl_->view = std::move(frustum);
  }
  impl_->cv.notify_all();
}

std::vector<Peer> ExploreClient::peers() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->peers;
}

std::optional<Peer> ExploreClient::last_capture_camera() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->capture_camera;
}

std::future<Texture> ExploreClient::request_texture() {
  Impl& m = *impl_;
  std::shared_ptr<Impl::Call> target;
  uint64_t id = 0;
  std::future<Texture> future;
  {
    std::lock_guard lock(m.mutex);
    if (!m.call || !m.welcomed) return failed_future<Texture>(ErrorCode::kUnavailable, "not connected");
    id = m.next_request_id++;
    future = m.textures[id].get_future();
    target = m.call;
  }
  v1::ExploreRequest request;
  request.mutable_texture_request()->set_request_id(id);
  if (target->send(std::move(request)) != rpc::SendResult::kQueued) {
    std::lock_guard lock(m.mutex);
    if (auto it = m.textures.find(id); it != m.textures.end()) {
      it->second.set_exception(std::make_exception_ptr(Error(ErrorCode::kUnavailable, "connection busy or closed")));
      m.textures.erase(it);
    }
  }
  return future;
}

std::future<uint32_t> ExploreClient::reset_region(const Box& region) {
  require(region.min.x <= region.max.x && region.min.y <= region.max.y && region.min.z <= region.max.z,
          ErrorCode::kInvalidArgument, "reset_region: min must not exceed max");
  Impl& m = *impl_;
  std::shared_ptr<Impl::Call> target;
  uint64_t id = 0;
  std::future<uint32_t> future;
  {
    std::lock_guard lock(m.mutex);
    if (!m.call || !m.welcomed) return failed_future<uint32_t>(ErrorCode::kUnavailable, "not connected");
    id = m.next_request_id++;
    future = m.resets[id].get_future();
    target = m.call;
  }
  v1::ExploreRequest request;
  request.mutable_reset()->set_request_id(id);
  auto* box = request.mutable_reset()->mutable_region()->mutable_box();
  to_proto(region.min, *box->mutable_min());
  to_proto(region.max, *box->mutable_max());
  if (target->send(std::move(request)) != rpc::SendResult::kQueued) {
    std::lock_guard lock(m.mutex);
    if (auto it = m.resets.find(id); it != m.resets.end()) {
      it->second.set_exception(std::make_exception_ptr(Error(ErrorCode::kUnavailable, "connection busy or closed")));
      m.resets.erase(it);
    }
  }
  return future;
}

}  // namespace slamcast::client
