#include "handoff.h"

#include <algorithm>
#include <future>

#include <spdlog/spdlog.h>

#include "locator.h"
#include "relay.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/ingest.grpc.pb.h"
#include "streams.h"

namespace slamcast::model_server {
namespace {

constexpr auto kWelcomeTimeout = std::chrono::seconds(10);
// A handoff whose acknowledgements stop advancing for this long is given up.
constexpr auto kProgressTimeout = std::chrono::seconds(30);
constexpr auto kCloseTimeout = std::chrono::seconds(10);
// What a message may hold besides its batch payload.
constexpr uint64_t kMessageOverhead = 4096;
// A copy whose capture just moved to the owner is not sent there: the capture clears the scene
// there and sends its whole model anyway (its hello may simply not have arrived yet); once it
// has, the owner refuses this copy as older.
constexpr auto kMovedGrace = std::chrono::seconds(3);
constexpr auto kAnnounceTimeout = std::chrono::seconds(1);

}  // namespace

// ---- PeerRing ----------------------------------------------------------------------------------

PeerRing::PeerRing(const std::string& spec, std::chrono::milliseconds resolve_interval) {
  rpc::RetryingDirectory::Hooks hooks;
  hooks.is_final = [](const Error& e) { return e.code() == ErrorCode::kInvalidArgument; };
  hooks.unresolved = [spec](const Error& e) {
    spdlog::warn("--peers {}: {}; no handoffs until it resolves", spec, e.what());
  };
  hooks.retry_failed = [](const Error& e) { spdlog::debug("--peers still unresolved: {}", e.what()); };
  hooks.resolved_late = [](const rpc::BackendDirectory& directory) {
    spdlog::info("--peers resolved: {} model servers", directory.ring()->backends().size());
  };
  hooks.prepare = [this](rpc::BackendDirectory& directory) {
    directory.on_change([this](const rpc::HashRing& ring) {
      note(ring);
      std::lock_guard lock(callback_mutex_);
      if (on_change_) on_change_();
    });
    note(*directory.ring());
  };
  hooks.adopted = [this] {
    std::lock_guard lock(callback_mutex_);
    if (on_change_) on_change_();
  };
  directory_ = std::make_unique<rpc::RetryingDirectory>(rpc::parse_backend_spec(spec), resolve_interval, std::move(hooks));
}

std::shared_ptr<const rpc::HashRing> PeerRing::ring() const {
  const auto directory = directory_->current();
  return directory ? directory->ring() : nullptr;
}

std::optional<std::string> PeerRing::owner(std::string_view scene) const {
  const auto current = ring();
  if (!current || current->empty()) return std::nullopt;
  return current->owner(scene);
}

void PeerRing::note(const rpc::HashRing& ring) {
  std::lock_guard lock(mutex_);
  const auto now = Clock::now();
  for (const auto& member : members_) {
    if (std::find(ring.backends().begin(), ring.backends().end(), member) == ring.backends().end()) {
      departed_[member] = now;
    }
  }
  for (const auto& member : ring.backends()) departed_.erase(member);
  std::erase_if(departed_, [&](const auto& entry) { return now - entry.second > kDepartedMemory; });
  members_ = ring.backends();
}

std::vector<std::string> PeerRing::others() const {
  std::lock_guard lock(mutex_);
  const auto now = Clock::now();
  std::vector<std::string> out;
  for (const auto& member : members_) {
    if (member != self_) out.push_back(member);
  }
  for (const auto& [member, left] : departed_) {
    if (member != self_ && now - left <= kDepartedMemory) out.push_back(member);
  }
  return out;
}

void PeerRing::on_change(std::function<void()> callback) {
  std::lock_guard lock(callback_mutex_);
  on_change_ = std::move(callback);
}

// ---- HandoffCall -------------------------------------------------------------------------------

// One handoff attempt's Ingest call; the sender thread waits on it.
class HandoffCall final : public rpc::ClientBidiStream<v1::IngestRequest, v1::IngestResponse> {
 public:
  HandoffCall() : ClientBidiStream(rpc::QueueLimits{HandoffSender::kWindow + 4, 0}) {}

  struct Progress {
    bool welcomed = false;
    uint64_t max_message_bytes = 0;
    uint64_t acked = 0;
    bool done = false;
  };
  // Waits until `condition(progress)` holds, the call ended, or the deadline passed.
  template <class Condition>
  Progress wait_until(Clock::time_point deadline, Condition condition) {
    std::unique_lock lock(mutex_);
    cv_.wait_until(lock, deadline, [&] { return progress_.done || condition(progress_); });
    return progress_;
  }
  // Wakes wait_until (a stop).
  void poke() { cv_.notify_all(); }

 protected:
  void on_message(v1::IngestResponse& response) override {
    {
      std::lock_guard lock(mutex_);
      if (response.has_welcome()) {
        progress_.welcomed = true;
        progress_.max_message_bytes = response.welcome().max_message_bytes();
      } else if (response.has_ack()) {
        progress_.acked = std::max(progress_.acked, response.ack().durable_sequence());
      } else if (response.has_error()) {
        spdlog::warn("handoff: the owner reports: {} (code {})", response.error().message(), response.error().code());
      }
    }
    cv_.notify_all();
  }
  void on_writable() override { cv_.notify_all(); }
  void on_done(const grpc::Status&) override {
    {
      std::lock_guard lock(mutex_);
      progress_.done = true;
    }
    cv_.notify_all();
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  Progress progress_;
};

// ---- HandoffSender -------------------------------------------------------------------------------

HandoffSender::HandoffSender(ServiceContext& context, PeerRing& peers, rpc::ChannelPool& channels)
    : context_(context), peers_(peers), channels_(channels), interval_(context.config.handoff_interval) {}

HandoffSender::~HandoffSender() { stop(); }

void HandoffSender::start() {
  auto check_self = [this](const rpc::HashRing& ring) {
    const auto& backends = ring.backends();
    if (std::find(backends.begin(), backends.end(), peers_.self()) == backends.end()) {
      spdlog::warn("handoffs: this server ({}) is not in the ring of --peers: it hands every scene to its owner and "
                   "takes no handoffs (a replica leaving the ring; otherwise check --advertise-address)",
                   peers_.self());
    }
  };
  if (const auto ring = peers_.ring()) check_self(*ring);
  peers_.on_change([this, check_self] {
    if (const auto ring = peers_.ring()) {
      channels_.retain(ring->backends());
      check_self(*ring);
    }
    {
      std::lock_guard lock(mutex_);
      ring_changed_ = true;
      nudged_ = true;
      announce_nudged_ = true;
    }
    cv_.notify_all();
  });
  thread_ = std::thread([this] { loop(); });
  announcer_ = std::thread([this] { announce_loop(); });
}

void HandoffSender::stop() {
  peers_.on_change(nullptr);
  std::shared_ptr<HandoffCall> call;
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    call = active_;
    if (announcing_ != nullptr) announcing_->TryCancel();
  }
  cv_.notify_all();
  if (call) {
    call->cancel();
    call->poke();
  }
  if (thread_.joinable()) thread_.join();
  if (announcer_.joinable()) announcer_.join();
}

void HandoffSender::nudge() {
  {
    std::lock_guard lock(mutex_);
    nudged_ = true;
  }
  cv_.notify_all();
}

void HandoffSender::prefer(const std::string& scene) {
  {
    std::lock_guard lock(mutex_);
    // Bounded by the scenes held here: only those are preferred (services.cpp).
    if (!preferred_.insert(scene).second) return;
    nudged_ = true;
  }
  cv_.notify_all();
}

template <class Condition>
bool HandoffSender::wait_until(Clock::time_point deadline, Condition condition) {
  std::unique_lock lock(mutex_);
  cv_.wait_until(lock, deadline, [&] { return stopping_ || condition(); });
  return !stopping_ && condition();
}

void HandoffSender::loop() {
  while (true) {
    bool ring_changed = false;
    {
      std::unique_lock lock(mutex_);
      cv_.wait_for(lock, interval_, [&] { return stopping_ || nudged_; });
      if (stopping_) return;
      nudged_ = false;
      ring_changed = std::exchange(ring_changed_, false);
    }
    // Owners changed: what waited for an owner that could not take it is tried at once.
    if (ring_changed) retries_.clear();
    try {
      round();
    } catch (const std::exception& e) {
      spdlog::error("handoffs: {}", e.what());
    }
  }
}

void HandoffSender::round() {
  const auto ring = peers_.ring();
  if (!ring || ring->empty()) return;
  const std::string& self = peers_.self();
  std::set<std::string> preferred;
  {
    std::lock_guard lock(mutex_);
    preferred.swap(preferred_);
  }
  // Scenes viewers wait for elsewhere first, without their backoff.
  auto scenes = context_.scenes.all();
  std::stable_partition(scenes.begin(), scenes.end(),
                        [&](const std::shared_ptr<Scene>& scene) { return preferred.count(scene->id()) != 0; });
  for (const auto& id : preferred) retries_.erase(id);
  std::map<std::string, Retry> kept;
  for (const auto& scene : scenes) {
    {
      std::lock_guard lock(mutex_);
      if (stopping_) return;
    }
    if (scene->retired()) continue;
    const std::string& owner = ring->owner(scene->id());
    if (owner == self || scene->relay().capture_active()) continue;
    if (const auto moved = scene->relay().moved_since(); moved && Clock::now() - *moved < kMovedGrace) continue;
    const SceneState state = scene->state();
    if (state.revision == 0) {
      // Never written here (what an unfinished arrival began): the copy that counts is elsewhere.
      if (drop(scene, state, scene->model_version())) {
        spdlog::info("scene {}: dropped the unfinished arrival of a scene owned by {}", scene->id(), owner);
      }
      continue;
    }
    auto retry = retries_.find(scene->id());
    if (retry != retries_.end() && Clock::now() < retry->second.next) {
      kept.insert(*retry);
      continue;
    }
    if (hand_off(scene, owner) == Outcome::kFailed) {
      if (retry == retries_.end()) {
        rpc::Backoff::Options options;
        options.initial = interval_;
        options.max = 16 * interval_;
        retry = retries_.emplace(scene->id(), Retry{Clock::now(), rpc::Backoff(options)}).first;
      }
      retry->second.next = Clock::now() + retry->second.backoff.next();
      kept.insert(*retry);
    }
  }
  retries_.swap(kept);
}

void HandoffSender::announce_loop() {
  while (true) {
    {
      std::unique_lock lock(mutex_);
      cv_.wait_for(lock, interval_, [&] { return stopping_ || announce_nudged_; });
      if (stopping_) return;
      announce_nudged_ = false;
    }
    try {
      announce();
    } catch (const std::exception& e) {
      spdlog::error("handoff announcements: {}", e.what());
    }
  }
}

void HandoffSender::announce() {
  const auto ring = peers_.ring();
  if (!ring || ring->empty()) return;
  const std::string& self = peers_.self();
  std::map<std::string, v1::AnnounceHandoffsRequest> by_owner;
  // Repeated every interval: valid until a few announcements were missed.
  const auto valid_for = std::min<std::chrono::milliseconds>(3 * interval_ + std::chrono::seconds(2),
                                                            std::chrono::minutes(10));
  for (const auto& scene : context_.scenes.all()) {
    if (scene->retired() || scene->relay().capture_active()) continue;
    const std::string& owner = ring->owner(scene->id());
    const uint64_t revision = scene->revision();
    if (owner == self || revision == 0) continue;
    auto& request = by_owner[owner];
    if (request.handoffs_size() >= static_cast<int>(SceneLocator::kMaxAnnouncedPerCall)) continue;  // the rest next time
    request.set_sender(self);
    request.set_valid_for_ms(static_cast<uint32_t>(valid_for.count()));
    auto* handoff = request.add_handoffs();
    handoff->set_scene_id(scene->id());
    handoff->set_revision(revision);
  }
  for (const auto& [owner, request] : by_owner) {
    grpc::ClientContext call;
    call.set_deadline(std::chrono::system_clock::now() + kAnnounceTimeout);
    {
      std::lock_guard lock(mutex_);
      if (stopping_) return;
      announcing_ = &call;
    }
    v1::AnnounceHandoffsResponse response;
    const grpc::Status status = v1::Ingest::NewStub(channels_.get(owner))->AnnounceHandoffs(&call, request, &response);
    {
      std::lock_guard lock(mutex_);
      announcing_ = nullptr;
    }
    if (status.ok()) {
      spdlog::debug("handoffs: announced {} copies to their owner {}", request.handoffs_size(), owner);
    } else {
      spdlog::debug("handoffs: {} took no announcement: {} {}", owner, static_cast<int>(status.error_code()),
                    status.error_message());
    }
  }
}

HandoffSender::Outcome HandoffSender::hand_off(const std::shared_ptr<Scene>& scene, const std::string& owner) {
  const std::string& id = scene->id();
  const SceneState state = scene->state();
  const uint64_t version = scene->model_version();
  std::vector<BlockKey> keys = scene->tsdf_keys();
  std::sort(keys.begin(), keys.end());

  v1::IngestRequest hello;
  auto* h = hello.mutable_hello();
  h->set_scene_id(id);
  h->set_source_id("handoff-" + context_.ids.session_id());
  h->set_voxel_size(state.voxel_size);
  h->set_truncation_distance(state.truncation);
  h->set_device_name(scene->relay().device_name());
  h->set_clears_scene(true);
  h->mutable_handoff()->set_revision(state.revision);
  h->mutable_handoff()->set_partial(state.arriving);
  h->mutable_handoff()->set_sender(peers_.self());

  auto call = std::make_shared<HandoffCall>();
  {
    std::lock_guard lock(mutex_);
    if (stopping_) return Outcome::kFailed;
    active_ = call;
  }
  ServerMetrics& metrics = context_.metrics;
  metrics.handoffs_started.Increment();
  spdlog::info("scene {}: handing the copy (revision {}, {} blocks) to its owner {}", id, state.revision, keys.size(),
               owner);
  auto stub = v1::Ingest::NewStub(channels_.get(owner));
  uint64_t sent_bytes = 0;
  const auto started = Clock::now();
  const uint64_t rate = context_.config.handoff_max_bytes_per_second;
  // Sends one message: waits for room in the window and in the bandwidth; false when the call
  // ended or the sender stops.
  auto send = [&](v1::IngestRequest&& request, uint64_t sequence) {
    const uint64_t bytes = request.ByteSizeLong();
    if (rate > 0) {
      const auto due = started + std::chrono::duration_cast<Clock::duration>(
                                     std::chrono::duration<double>(static_cast<double>(sent_bytes) / rate));
      wait_until(due, [] { return false; });
    }
    while (true) {
      {
        std::lock_guard lock(mutex_);
        if (stopping_) return false;
      }
      if (sequence > 0) {
        const auto progress = call->wait_until(Clock::now() + kProgressTimeout,
                                               [&](const HandoffCall::Progress& p) { return sequence <= p.acked + kWindow; });
        if (progress.done || sequence > progress.acked + kWindow) return false;
      }
      const auto result = call->send(std::move(request));  // left with us when full
      if (result == rpc::SendResult::kQueued) break;
      if (result == rpc::SendResult::kClosed) return false;
      call->wait_until(Clock::now() + std::chrono::milliseconds(50), [](const HandoffCall::Progress&) { return false; });
    }
    sent_bytes += bytes;
    metrics.handoff_sent_bytes.Increment(static_cast<double>(bytes));
    return true;
  };
  // Ends the attempt: the call is cancelled (when still open) and gone before the copy is touched.
  auto end_call = [&] {
    call->cancel();
    call->wait_for(kCloseTimeout);
    std::lock_guard lock(mutex_);
    active_.reset();
  };
  auto failed = [&](const std::string& why) {
    end_call();
    metrics.handoffs_failed.Increment();
    spdlog::warn("scene {}: handoff to {} failed ({}); the copy stays, retried later", id, owner, why);
    return Outcome::kFailed;
  };

  call->send(std::move(hello));
  call->start([&](grpc::ClientContext* ctx, grpc::ClientBidiReactor<v1::IngestRequest, v1::IngestResponse>* reactor) {
    ctx->set_wait_for_ready(false);
    stub->async()->Stream(ctx, reactor);
  });
  const auto welcome =
      call->wait_until(Clock::now() + kWelcomeTimeout, [](const HandoffCall::Progress& p) { return p.welcomed; });
  if (!welcome.welcomed) {
    if (!welcome.done) return failed("no welcome");
    const grpc::Status status = call->wait();
    if (status.error_code() == grpc::StatusCode::ALREADY_EXISTS) {
      // Only a server that says which revision it holds has decided on this copy.
      const auto& trailing = call->context().GetServerTrailingMetadata();
      const auto held = trailing.find(IngestStream::kRevisionMetadata);
      uint64_t revision = 0;
      if (held != trailing.end()) {
        revision = std::strtoull(std::string(held->second.data(), held->second.size()).c_str(), nullptr, 10);
      }
      if (held != trailing.end() && revision >= state.revision) {
        end_call();
        metrics.handoffs_refused.Increment();
        spdlog::info("scene {}: {} holds revision {} (this copy: {}); the copy here goes", id, owner, revision,
                     state.revision);
        if (drop(scene, state, version)) return Outcome::kRefused;
        return Outcome::kFailed;
      }
    }
    return failed("status " + std::to_string(static_cast<int>(status.error_code())) + ": " + status.error_message());
  }

  // The whole copy: ClearScene, the blocks in key order, the camera, EndOfScene.
  const uint64_t limit =
      std::min<uint64_t>(welcome.max_message_bytes ? welcome.max_message_bytes : UINT64_MAX,
                         static_cast<uint64_t>(context_.config.flags.server.max_message_bytes)) -
      kMessageOverhead;
  uint64_t sequence = 1;
  {
    v1::IngestRequest clear;
    clear.mutable_clear()->set_sequence(sequence);
    if (!send(std::move(clear), sequence)) return failed("the call ended");
  }
  // Blocks are encoded one by one (each its own zstd frame, as the per-block batch layout
  // wants) on the worker pool, then assembled; a batch takes as many as fit the owner's limit.
  const codec::CodecId codec = codec::CodecId::kTsdfShuffleZstd;
  std::vector<std::vector<uint8_t>> payloads;
  std::vector<uint8_t> present;
  std::vector<uint8_t> bytes;
  size_t next = 0;
  while (next < keys.size()) {
    if (scene->retired() || scene->relay().capture_active() || scene->model_version() != version ||
        peers_.owner(id) != owner) {
      return failed("the scene or its owner changed meanwhile");
    }
    const size_t count = std::min<size_t>(context_.config.handoff_batch_blocks, keys.size() - next);
    payloads.resize(count);
    present.assign(count, 0);
    context_.pool.parallel_for(0, count, 16, [&](size_t begin, size_t end) {
      TsdfBlock block;
      for (size_t i = begin; i < end; ++i) {
        payloads[i].clear();
        if (!scene->copy_tsdf_block(keys[next + i], block)) continue;  // removed meanwhile
        codec::encode_tsdf_block(codec, block, payloads[i]);
        present[i] = 1;
      }
    });
    codec::BatchBuilder builder(codec);
    size_t taken = 0;
    uint64_t batch_bytes = 0;
    for (; taken < count; ++taken) {
      if (!present[taken]) continue;
      // Keys, lengths and the header take a few bytes per block besides the payloads.
      const uint64_t more = payloads[taken].size() + 24;
      if (builder.size() > 0 && batch_bytes + more > limit) break;  // the rest goes in the next message
      builder.add(keys[next + taken], payloads[taken]);
      batch_bytes += more;
    }
    next += taken;
    if (builder.size() == 0) continue;
    const auto blocks_in_batch = static_cast<uint32_t>(builder.size());
    builder.finish(bytes);
    v1::IngestRequest request;
    auto* blocks = request.mutable_blocks();
    blocks->set_sequence(++sequence);
    blocks->mutable_batch()->set_codec(v1::BLOCK_CODEC_TSDF_SHUFFLE_ZSTD);
    blocks->mutable_batch()->set_block_count(blocks_in_batch);
    blocks->mutable_batch()->set_payload(bytes.data(), bytes.size());
    if (!send(std::move(request), sequence)) return failed("the call ended");
  }
  if (const auto camera = scene->relay().last_camera()) {
    v1::IngestRequest update;
    *update.mutable_camera() = *camera;
    if (!send(std::move(update), 0)) return failed("the call ended");
  }
  {
    v1::IngestRequest end;
    end.mutable_end()->set_sequence(++sequence);
    if (!send(std::move(end), sequence)) return failed("the call ended");
  }
  // Durable at the owner, then the clean end of the call.
  uint64_t acked = 0;
  while (true) {
    const auto progress = call->wait_until(Clock::now() + kProgressTimeout,
                                           [&](const HandoffCall::Progress& p) { return p.acked > acked || p.acked >= sequence; });
    if (progress.acked >= sequence) break;
    if (progress.done || progress.acked <= acked) return failed("EndOfScene was not acknowledged");
    acked = progress.acked;
    std::lock_guard lock(mutex_);
    if (stopping_) return failed("stopping");
  }
  call->writes_done();
  const auto status = call->wait_for(kCloseTimeout);
  if (!status || !status->ok()) return failed(status ? status->error_message() : "the call did not end");
  {
    std::lock_guard lock(mutex_);
    active_.reset();
  }
  if (!drop(scene, state, version, &metrics.handoffs_completed)) {
    spdlog::warn("scene {}: changed here while it was handed to {}; it is handed off again", id, owner);
    return Outcome::kFailed;
  }
  spdlog::info("scene {}: handed to {} ({} blocks, {} bytes); the copy here is deleted", id, owner, keys.size(),
               sent_bytes);
  return Outcome::kCompleted;
}

bool HandoffSender::drop(const std::shared_ptr<Scene>& scene, const SceneState& state, uint64_t model_version,
                         prometheus::Counter* outcome) {
  std::promise<bool> retired;
  auto future = retired.get_future();
  // On the strand, ordered with every hello and message: nothing may have changed the copy.
  scene->post([&] {
    bool unchanged = false;
    try {
      unchanged = !scene->retired() && !scene->relay().capture_active() && scene->state() == state &&
                  scene->model_version() == model_version;
      if (unchanged) scene->retire();
    } catch (const std::exception& e) {
      spdlog::error("scene {}: cannot retire: {}", scene->id(), e.what());
      unchanged = false;
    }
    retired.set_value(unchanged);
  });
  if (!future.get()) return false;
  // Counted once retired, before the copy leaves the registry: whoever sees it gone sees it counted.
  if (outcome != nullptr) outcome->Increment();
  context_.metrics.copies_dropped.Increment();
  scene->drain();
  scene->wait_snapshot();
  context_.scenes.remove(scene);
  return true;
}

}  // namespace slamcast::model_server
