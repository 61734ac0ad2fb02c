#include "slamcast/model_server/scene.h"

#include <algorithm>
#include <iterator>

#include <spdlog/spdlog.h>

#include "relay.h"
#include "slamcast/mc/convert.h"

namespace slamcast::model_server {

Scene::Scene(SceneMeta meta, const SceneOptions& options, ThreadPool& pool, SceneMetrics metrics)
    : id_(std::move(meta.scene_id)),
      pool_(pool),
      metrics_(metrics),
      tsdf_index_(hashing::TableOptions{.capacity = 1 << 14}),
      mc_index_(hashing::TableOptions{.capacity = 1 << 14}),
      relay_(std::make_unique<SceneRelay>(*this)) {
  codec_users_[mc_codec_index(options.default_codec)] = 1;  // the default is always encoded
  state_.voxel_size = meta.voxel_size;
  state_.truncation = meta.truncation;
  arrival_touched_ = Clock::now();
}

Scene::~Scene() {
  drain();
  wait_snapshot();
}

// ---- State ---------------------------------------------------------------------------------

SceneMeta Scene::meta() const {
  std::lock_guard lock(state_mutex_);
  return SceneMeta{id_, state_.voxel_size, state_.truncation};
}

float Scene::voxel_size() const {
  std::lock_guard lock(state_mutex_);
  return state_.voxel_size;
}

SceneState Scene::state() const {
  std::lock_guard lock(state_mutex_);
  return state_;
}

void Scene::restore_state(const SceneState& state) {
  std::lock_guard lock(state_mutex_);
  state_ = state;
}

void Scene::change_state(const SceneState& next) {
  SceneState previous;
  {
    std::lock_guard lock(state_mutex_);
    previous = state_;
  }
  if (next == previous) return;
  if (storage_ != nullptr) {
    LogRecord record;
    record.type = LogRecord::Type::kState;
    record.state = next;
    storage_->append(record);
  }
  {
    std::lock_guard lock(state_mutex_);
    state_ = next;
  }
  if (next.voxel_size != previous.voxel_size || next.truncation != previous.truncation) {
    relay_->end_viewers(kSceneRecreated);
    std::lock_guard lock(sessions_mutex_);
    sessions_.clear();
  }
  if (next.arriving && !previous.arriving) relay_->send_viewers_away(kSceneArriving);
  if (!next.arriving && previous.arriving) {
    convert_deferred();
    relay_->welcome_viewers(kSceneArriving);
  }
}

void Scene::log_capture() {
  CaptureInfo capture = relay_->capture_info();
  if (capture == logged_capture_) return;
  if (storage_ != nullptr) {
    LogRecord record;
    record.type = LogRecord::Type::kCapture;
    record.capture = capture;
    storage_->append(record);
  }
  logged_capture_ = std::move(capture);
}

void Scene::restore_capture(const CaptureInfo& capture, uint64_t camera_peer_id) {
  relay_->restore_capture(capture, camera_peer_id);
  logged_capture_ = capture;
}

Clock::time_point Scene::arrival_touched() const {
  std::lock_guard lock(state_mutex_);
  return arrival_touched_;
}

void Scene::touch_arrival() {
  std::lock_guard lock(state_mutex_);
  arrival_touched_ = Clock::now();
}

void Scene::retire() {
  retired_.store(true, std::memory_order_release);
  relay_->send_viewers_away(kSceneMoved);
  {
    std::lock_guard lock(sessions_mutex_);
    sessions_.clear();
  }
  if (metrics_.model_blocks) metrics_.model_blocks->Set(0);
  if (metrics_.active_sessions) metrics_.active_sessions->Set(0);
}

// ---- Snapshots -------------------------------------------------------------------------------

bool Scene::snapshot() {
  if (retired() || snapshot_running_.exchange(true)) return false;
  post([this] {
    auto done = [this] {
      std::lock_guard lock(snapshot_mutex_);
      snapshot_running_ = false;
      snapshot_done_.notify_all();
    };
    if (!storage_ || retired() || model_version() == snapshot_version_) {
      done();
      return;
    }
    SceneStorage::SnapshotCut cut;
    try {
      cut = storage_->start_snapshot(applied_, state(), relay_->capture_info());
    } catch (const std::exception& e) {
      spdlog::error("scene {}: snapshot not started: {}", id(), e.what());
      done();
      return;
    }
    snapshot_version_ = model_version();
    // A thread of its own: writing a large model takes a while and must not hold up the pool.
    std::lock_guard lock(snapshot_mutex_);
    if (snapshot_thread_.joinable()) snapshot_thread_.join();  // the previous one has ended
    snapshot_thread_ = std::thread([this, cut, done] {
      std::vector<BlockKey> keys = tsdf_keys();
      std::sort(keys.begin(), keys.end());
      size_t next = 0;
      try {
        storage_->write_snapshot(cut, [&](std::vector<BlockKey>& out_keys, std::vector<TsdfBlock>& out_blocks) {
          if (next >= keys.size()) return false;
          const size_t end = std::min(keys.size(), next + 1024);
          out_blocks.reserve(end - next);
          std::shared_lock lock(tsdf_mutex_);
          for (; next < end; ++next) {
            const TsdfBlock* block = find_tsdf(keys[next]);
            if (block == nullptr) continue;  // removed meanwhile: the log says so
            out_keys.push_back(keys[next]);
            out_blocks.push_back(*block);
          }
          return true;
        });
        spdlog::info("scene {}: snapshot {} with {} blocks", id(), cut.segment, keys.size());
      } catch (const std::exception& e) {
        spdlog::error("scene {}: snapshot failed (the log keeps everything): {}", id(), e.what());
      }
      done();
    });
  });
  return true;
}

void Scene::wait_snapshot() {
  std::unique_lock lock(snapshot_mutex_);
  snapshot_done_.wait(lock, [&] { return !snapshot_running_.load(); });
  if (snapshot_thread_.joinable()) snapshot_thread_.join();
}

// ---- Strand --------------------------------------------------------------------------------

void Scene::post(std::function<void()> job) {
  bool start = false;
  {
    std::lock_guard lock(strand_mutex_);
    strand_jobs_.push_back(std::move(job));
    start = !strand_running_;
    strand_running_ = true;
  }
  if (start) pool_.submit([this] { run_strand(); });
}

void Scene::run_strand() {
  while (true) {
    std::function<void()> job;
    {
      std::lock_guard lock(strand_mutex_);
      if (strand_jobs_.empty()) {
        strand_running_ = false;
        strand_idle_.notify_all();
        return;
      }
      job = std::move(strand_jobs_.front());
      strand_jobs_.pop_front();
    }
    try {
      job();
    } catch (const std::exception& e) {
      spdlog::error("scene {}: {}", id(), e.what());
    }
  }
}

size_t Scene::queued_jobs() {
  std::lock_guard lock(strand_mutex_);
  return strand_jobs_.size();
}

void Scene::require_room(std::span<const BlockKey> keys) const {
  if (tsdf_store_.used() + keys.size() > TsdfStore::kMaxSlots) {
    throw Error(ErrorCode::kResourceExhausted, "the scene holds the most blocks it can (" +
                                                   std::to_string(TsdfStore::kMaxSlots) + ")");
  }
}

void Scene::drain() {
  std::unique_lock lock(strand_mutex_);
  strand_idle_.wait(lock, [&] { return !strand_running_ && strand_jobs_.empty(); });
}

// ---- TSDF map --------------------------------------------------------------------------------

void Scene::store_tsdf(BlockKey key, const TsdfBlock& block) {
  if (const auto slot = tsdf_index_.find_one(key)) {
    tsdf_store_[*slot] = block;
    return;
  }
  const uint32_t slot = tsdf_store_.allocate();
  tsdf_store_[slot] = block;
  tsdf_index_.insert_one(key, slot);
}

bool Scene::erase_tsdf(BlockKey key) {
  const auto slot = tsdf_index_.find_one(key);
  if (!slot) return false;
  tsdf_index_.erase_one(key);
  tsdf_store_.release(*slot);
  return true;
}

const TsdfBlock* Scene::find_tsdf(BlockKey key) const {
  const auto slot = tsdf_index_.find_one(key);
  return slot ? &tsdf_store_[*slot] : nullptr;
}

bool Scene::copy_tsdf_block(BlockKey key, TsdfBlock& out) const {
  std::shared_lock lock(tsdf_mutex_);
  const TsdfBlock* block = find_tsdf(key);
  if (block == nullptr) return false;
  out = *block;
  return true;
}

std::vector<BlockKey> Scene::tsdf_keys() const { return tsdf_index_.keys(); }

// ---- MC map ----------------------------------------------------------------------------------

std::shared_ptr<const McRecord> Scene::mc_record(BlockKey key) const {
  const auto slot = mc_index_.find_one(key);
  if (!slot) return nullptr;
  auto record = mc_store_[*slot].load(std::memory_order_acquire);
  return record && record->key() == key ? record : nullptr;
}

std::vector<BlockKey> Scene::surface_keys() const {
  std::vector<BlockKey> keys;
  keys.reserve(surface_block_count());
  mc_index_.for_each([&](BlockKey key, uint32_t slot) {
    const auto record = mc_store_[slot].load(std::memory_order_acquire);
    if (record && record->key() == key && record->surface()) keys.push_back(key);
  });
  return keys;
}

void Scene::use_codec(codec::CodecId codec, int delta) { codec_users_[mc_codec_index(codec)] += delta; }

// ---- Model changes -------------------------------------------------------------------------

size_t Scene::apply_blocks(std::span<const BlockKey> keys, std::span<const TsdfBlock> blocks) {
  require(keys.size() == blocks.size(), ErrorCode::kInvalidArgument, "apply_blocks: one block per key");
  {
    std::unique_lock lock(tsdf_mutex_);
    for (size_t i = 0; i < keys.size(); ++i) store_tsdf(keys[i], blocks[i]);
  }
  return reconvert(mc::affected_mc_blocks(keys));
}

void Scene::apply_blocks_deferred(std::span<const BlockKey> keys, std::span<const TsdfBlock> blocks) {
  restore_blocks(keys, blocks);
  if (keys.empty()) return;
  const auto [lowest, highest] = std::minmax_element(keys.begin(), keys.end());
  if (deferred_high_ && !(*deferred_high_ < *lowest)) deferred_in_order_ = false;
  if (!deferred_high_ || *deferred_high_ < *highest) deferred_high_ = *highest;
  const std::vector<BlockKey> affected = mc::affected_mc_blocks(keys);
  std::vector<BlockKey> merged;
  merged.reserve(deferred_.size() + affected.size());
  std::set_union(deferred_.begin(), deferred_.end(), affected.begin(), affected.end(), std::back_inserter(merged));
  deferred_.swap(merged);
  if (!deferred_in_order_) return;
  // Ready: every block it reads (itself and its seven neighbours in positive direction) is at
  // or below the largest key stored, so it came already or never comes.
  const BlockKey high = *deferred_high_;
  const auto waits = std::stable_partition(deferred_.begin(), deferred_.end(), [&](BlockKey key) {
    const BlockCoord c = key.coord();
    for (int i = 0; i < 8; ++i) {
      const BlockCoord p = c + mc::neighbour_offset(i);
      if (BlockKey::in_range(p.x, p.y, p.z) && high < BlockKey(p)) return false;
    }
    return true;
  });
  std::vector<BlockKey> ready(deferred_.begin(), waits);
  deferred_.erase(deferred_.begin(), waits);
  if (!ready.empty()) reconvert(ready);
}

void Scene::restart_deferred_order() {
  deferred_high_.reset();
  deferred_in_order_ = true;
}

void Scene::convert_deferred() {
  restart_deferred_order();
  if (deferred_.empty()) return;
  const std::vector<BlockKey> keys = std::move(deferred_);
  deferred_.clear();
  reconvert(keys);
}

size_t Scene::apply_removal(std::span<const BlockKey> keys) {
  std::vector<BlockKey> removed;
  {
    std::unique_lock lock(tsdf_mutex_);
    for (BlockKey key : keys) {
      if (key.valid() && erase_tsdf(key)) removed.push_back(key);
    }
  }
  if (!removed.empty()) reconvert(mc::affected_mc_blocks(removed));
  return removed.size();
}

void Scene::restore_blocks(std::span<const BlockKey> keys, std::span<const TsdfBlock> blocks) {
  require(keys.size() == blocks.size(), ErrorCode::kInvalidArgument, "restore_blocks: one block per key");
  std::unique_lock lock(tsdf_mutex_);
  for (size_t i = 0; i < keys.size(); ++i) store_tsdf(keys[i], blocks[i]);
}

void Scene::restore_removal(std::span<const BlockKey> keys) {
  std::unique_lock lock(tsdf_mutex_);
  for (BlockKey key : keys) {
    if (key.valid()) erase_tsdf(key);
  }
}

void Scene::rebuild_mc() {
  std::vector<BlockKey> keys = tsdf_keys();
  std::sort(keys.begin(), keys.end());
  reconvert(keys);
}

size_t Scene::reconvert(const std::vector<BlockKey>& keys) {
  const uint64_t version = model_version() + 1;
  std::array<bool, kMcCodecCount> encode{};
  for (size_t c = 0; c < kMcCodecCount; ++c) encode[c] = codec_users_[c].load() > 0;
  const codec::CodecId codecs[kMcCodecCount] = {codec::CodecId::kMcCompact, codec::CodecId::kMcZstd};

  // Conversion and encoding run on the pool; nothing here writes shared state.
  std::vector<Change> changes(keys.size());
  std::vector<uint8_t> changed(keys.size(), 0);
  auto lookup = [this](BlockKey k) { return find_tsdf(k); };
  pool_.parallel_for(0, keys.size(), 16, [&](size_t begin, size_t end) {
    McBlock block;
    for (size_t i = begin; i < end; ++i) {
      const BlockKey key = keys[i];
      const auto old = mc_record(key);
      if (find_tsdf(key) == nullptr) {
        if (old) {
          changes[i] = Change{key, nullptr, old->surface() ? version : old->surface_until()};
          changed[i] = 1;
        }
        continue;
      }
      mc::convert_block(mc::gather_neighbourhood(key, lookup), block);
      const bool surface = !block.empty();
      if (old && (old->surface() ? surface && old->block() == block : !surface)) continue;  // unchanged
      // A key deleted before (a reset, a clear) keeps the version up to which sessions may
      // hold its surface, or a session that still shows it would never be told it is gone.
      const uint64_t before = old ? (old->surface() ? version : old->surface_until()) : erased_surface_until(key);
      const uint64_t surface_until = surface ? 0 : before;
      auto record = std::make_shared<const McRecord>(key, version, surface_until, block);
      if (surface) {
        for (size_t c = 0; c < kMcCodecCount; ++c) {
          if (encode[c]) record->prepare(codecs[c]);
        }
      }
      changes[i] = Change{key, std::move(record), surface_until};
      changed[i] = 1;
    }
  });
  std::vector<Change> published;
  for (size_t i = 0; i < keys.size(); ++i) {
    if (changed[i]) published.push_back(std::move(changes[i]));
  }
  if (!published.empty()) publish(published);
  return published.size();
}

uint64_t Scene::erased_surface_until(BlockKey key) const {
  const auto it = erased_surface_until_.find(key.packed());
  return it == erased_surface_until_.end() ? 0 : it->second;
}

void Scene::publish(std::vector<Change>& changes) {
  std::vector<std::shared_ptr<Session>> sessions;
  {
    std::lock_guard lock(publish_mutex_);
    const uint64_t version = model_version() + 1;
    ptrdiff_t surface_delta = 0;
    for (Change& change : changes) {
      const auto slot = mc_index_.find_one(change.key);
      if (slot) {
        const auto old = mc_store_[*slot].load(std::memory_order_relaxed);
        if (old && old->surface()) --surface_delta;
      }
      if (change.record) {
        erased_surface_until_.erase(change.key.packed());
        if (change.record->surface()) ++surface_delta;
        if (slot) {
          mc_store_[*slot].store(change.record, std::memory_order_release);
        } else {
          const uint32_t fresh = mc_store_.allocate();
          mc_store_[fresh].store(change.record, std::memory_order_release);
          mc_index_.insert_one(change.key, fresh);
        }
      } else if (slot) {
        if (change.surface_until > 0) erased_surface_until_[change.key.packed()] = change.surface_until;
        mc_index_.erase_one(change.key);
        mc_store_[*slot].store(nullptr, std::memory_order_release);
        mc_store_.release(*slot);
      }
    }
    surface_blocks_.fetch_add(static_cast<size_t>(surface_delta), std::memory_order_relaxed);
    model_version_.store(version, std::memory_order_release);
    std::lock_guard sessions_lock(sessions_mutex_);
    sessions.reserve(sessions_.size());
    for (const auto& [id, session] : sessions_) sessions.push_back(session);
  }
  if (metrics_.model_blocks) metrics_.model_blocks->Set(static_cast<double>(surface_block_count()));

  // A change concerns a session when the block has a surface now, or had one after the session
  // began (the session may hold it and must be told it is gone).
  std::vector<BlockKey> keys;
  for (const Change& change : changes) {
    if ((change.record && change.record->surface()) || change.surface_until > 0) keys.push_back(change.key);
  }
  if (keys.empty()) return;
  std::vector<BlockKey> session_keys;
  for (const auto& session : sessions) {
    session_keys.clear();
    for (const Change& change : changes) {
      if ((change.record && change.record->surface()) || change.surface_until > session->base_version()) {
        session_keys.push_back(change.key);
      }
    }
    if (!session_keys.empty()) session->pending().insert(session_keys);
  }
  // After the sets: a walk that reaches these entries finds the keys in the sets.
  journal_.append(keys);
  if (journal_.size() > 2 * mc_index_.size() + (1u << 16)) compact_journal();
}

void Scene::compact_journal() {
  const auto all = sessions();
  std::vector<uint64_t*> cursors;
  cursors.reserve(all.size());
  for (const auto& session : all) cursors.push_back(&session->journal_cursor());
  journal_.compact([this](BlockKey key) { return mc_index_.contains_one(key); }, cursors);
}

// ---- Sessions --------------------------------------------------------------------------------

std::shared_ptr<Session> Scene::create_session(const std::string& id, uint64_t peer_id) {
  std::shared_ptr<Session> session;
  {
    std::lock_guard lock(publish_mutex_);
    session = std::make_shared<Session>(id, peer_id, model_version(), surface_block_count());
    std::lock_guard sessions_lock(sessions_mutex_);
    sessions_[id] = session;
  }
  // Changes published from here on reach the set through publish(); the fill adds the rest.
  const std::vector<BlockKey> keys = surface_keys();
  session->pending().insert(keys);
  return session;
}

std::shared_ptr<Session> Scene::find_session(const std::string& id) const {
  std::lock_guard lock(sessions_mutex_);
  const auto it = sessions_.find(id);
  return it == sessions_.end() ? nullptr : it->second;
}

void Scene::remove_session(const std::string& id) {
  std::lock_guard lock(sessions_mutex_);
  sessions_.erase(id);
}

std::vector<std::shared_ptr<Session>> Scene::sessions() const {
  std::lock_guard lock(sessions_mutex_);
  std::vector<std::shared_ptr<Session>> out;
  out.reserve(sessions_.size());
  for (const auto& [id, session] : sessions_) out.push_back(session);
  return out;
}

size_t Scene::pending_blocks() const {
  size_t total = 0;
  for (const auto& session : sessions()) total += session->pending().size();
  return total;
}

std::vector<BlockKey> Scene::take_keys(Session& session, size_t n, Strategy strategy, const BlockFrustum* view) {
  auto& pending = session.pending();
  std::vector<BlockKey> keys;
  if (n == 0 || pending.empty()) return keys;
  keys.reserve(std::min(n, pending.size()));
  auto take = [&](BlockKey key) {
    if (pending.erase_one(key) != hashing::Status::kErased) return false;
    keys.push_back(key);
    return true;
  };

  if (strategy == Strategy::kRandom) {
    keys = pending.extract(n, hashing::ExtractOrder::kRandom);
  } else {
    if (strategy == Strategy::kVisibleFirst && view != nullptr) {
      std::vector<std::pair<float, BlockKey>> visible;
      pending.for_each([&](BlockKey key) {
        if (view->visible(key)) visible.emplace_back(view->distance2(key), key);
      });
      const size_t wanted = std::min(n, visible.size());
      std::partial_sort(visible.begin(), visible.begin() + static_cast<ptrdiff_t>(wanted), visible.end(),
                        [](const auto& a, const auto& b) { return a.first < b.first; });
      for (size_t i = 0; i < visible.size() && keys.size() < n; ++i) take(visible[i].second);
    }
    if (keys.size() < n) journal_.walk(session.journal_cursor(), n - keys.size(), take);
    // Keys put back after a reconnect (or inserted while their entry is being appended) are
    // not ahead of the cursor: take them from the set itself.
    if (keys.size() < n && !pending.empty()) {
      auto rest = pending.extract(n - keys.size(), hashing::ExtractOrder::kArbitrary);
      keys.insert(keys.end(), rest.begin(), rest.end());
    }
  }
  session.shrink_pending();
  return keys;
}

void Scene::requeue(Session& session, std::span<const BlockKey> keys) {
  if (!keys.empty()) session.pending().insert(keys);
}

}  // namespace slamcast::model_server
