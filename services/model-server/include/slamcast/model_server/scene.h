#pragma once
// The model of one scene and its exploration sessions (paper section 4.2).
//
// Model: the TSDF block map (concurrent HashMap key -> slot of a block store), the MC block map
// (key -> slot holding the current McRecord), a model version that grows with every change,
// and the generation journal. An incoming TSDF block replaces the stored one; it and its
// seven neighbours in negative direction are converted again (libs/mc), and every MC block
// whose content changed becomes a new McRecord (a new version, its payloads encoded once) and
// goes into the stream set of every session of the scene.
//
// Threads: the model changes only through apply_*(), which run one at a time on the scene's
// strand (post()); the conversion inside runs on the worker pool. Requests (take_keys,
// mc_record) run on any thread at the same time: the maps are concurrent, records are
// immutable and shared, and a replaced record stays alive while a request holds it.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <span>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include "slamcast/codec/block_batch.h"
#include "slamcast/core/block_key.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/core/voxel.h"
#include "slamcast/hashing/hash_map.h"
#include "slamcast/model_server/frustum.h"
#include "slamcast/model_server/journal.h"
#include "slamcast/model_server/mc_record.h"
#include "slamcast/model_server/metrics.h"
#include "slamcast/model_server/session.h"
#include "slamcast/model_server/slot_store.h"
#include "slamcast/model_server/storage.h"

namespace slamcast::model_server {

struct SceneOptions {
  // Codec whose payloads every published record gets right away.
  codec::CodecId default_codec = codec::CodecId::kMcCompact;
};

enum class Strategy { kGenerationOrder, kVisibleFirst, kRandom };

class SceneRelay;

class Scene {
 public:
  Scene(SceneMeta meta, const SceneOptions& options, ThreadPool& pool, SceneMetrics metrics);
  ~Scene();
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;

  // The id and the current voxel size and truncation (a ClearScene may change them).
  SceneMeta meta() const;
  const std::string& id() const { return id_; }
  float voxel_size() const;

  // ---- State: revision, arrival, voxel size (ingest.proto; storage.h SceneState) ----

  SceneState state() const;
  uint64_t revision() const { return state().revision; }
  bool arriving() const { return state().arriving; }
  // On the strand (or before the scene is shared): takes `next` and logs it when it differs
  // (durable with the next sync). Viewers are sent away (UNAVAILABLE kSceneArriving) when the
  // scene starts arriving and welcomed when it stops; a new voxel size or truncation ends
  // every viewer's call and forgets the sessions (their blocks have the old size).
  void change_state(const SceneState& next);
  // Recovery, before the scene is shared: the stored state, not logged again.
  void restore_state(const SceneState& state);
  // ---- The capture that made the model (device name, last camera; storage.h CaptureInfo) ----

  // On the strand: logs what the relay knows of the capture when it changed since it was last
  // logged (durable with the next sync), so that it survives a restart and a handoff takes it.
  void log_capture();
  // Recovery, before the scene is shared: the stored capture; its camera gets `camera_peer_id`.
  void restore_capture(const CaptureInfo& capture, uint64_t camera_peer_id);

  // When the last handoff call into the scene ended (or the scene was recovered): an arrival
  // no handoff continues is given up some time after (ModelServer's housekeeping).
  Clock::time_point arrival_touched() const;
  void touch_arrival();

  // ---- Retirement: the copy moved to its owner ----

  // On the strand: nothing writes into the scene any more (a hello that finds it must start
  // over), its viewers' calls end with UNAVAILABLE kSceneMoved, its sessions are forgotten.
  void retire();
  bool retired() const { return retired_.load(std::memory_order_acquire); }

  // ---- Model changes (on the strand, or before the scene is shared) ----

  // Stores the blocks (replacing stored versions) and publishes the MC blocks that changed;
  // returns how many were published. `keys` are distinct.
  size_t apply_blocks(std::span<const BlockKey> keys, std::span<const TsdfBlock> blocks);
  // The same for a scene that is arriving (nobody views it), whose blocks come in ascending key
  // order (a handoff): each MC block is computed once, as soon as every TSDF block it reads
  // has come or never will (its keys are below the largest key stored), rather than a block
  // and its seven neighbours again with every batch; the rest when the arrival ends
  // (change_state). Keys out of order leave everything for the end. restart_deferred_order()
  // starts a new ascending run (a handoff's ClearScene).
  void apply_blocks_deferred(std::span<const BlockKey> keys, std::span<const TsdfBlock> blocks);
  void restart_deferred_order();
  // Deletes the blocks (unknown keys are ignored) and publishes what that changes; returns how
  // many blocks were deleted.
  size_t apply_removal(std::span<const BlockKey> keys);

  // Recovery: TSDF blocks stored or deleted without conversion, then every MC block computed.
  void restore_blocks(std::span<const BlockKey> keys, std::span<const TsdfBlock> blocks);
  void restore_removal(std::span<const BlockKey> keys);
  void rebuild_mc();

  // Sequence numbers per source: applied (in the model) and durable (acknowledgeable).
  SourceSequences& applied_sequences() { return applied_; }
  SourceSequences& durable_sequences() { return durable_; }

  void attach_storage(std::unique_ptr<SceneStorage> storage) { storage_ = std::move(storage); }
  SceneStorage* storage() { return storage_.get(); }
  // Starts a snapshot if the model changed since the last one: the cut is made on the strand
  // and the blocks are written by a pool thread while ingest goes on (storage.h). False when
  // there is no storage or a snapshot is running.
  bool snapshot();
  // Waits until no snapshot runs.
  void wait_snapshot();

  // Largest TSDF batch accepted from a source.
  static constexpr uint32_t kMaxBlocksPerBatch = 65536;
  // Error(kResourceExhausted) when storing these keys would exceed the scene's block store.
  void require_room(std::span<const BlockKey> keys) const;

  // Runs jobs one at a time, in order, on the pool.
  void post(std::function<void()> job);
  // Jobs posted and not yet started.
  size_t queued_jobs();
  // Blocks until every job posted so far has run.
  void drain();

  // ---- Reads (any thread) ----

  uint64_t model_version() const { return model_version_.load(std::memory_order_acquire); }
  size_t tsdf_block_count() const { return tsdf_index_.size(); }
  // MC blocks with a surface.
  size_t surface_block_count() const { return surface_blocks_.load(std::memory_order_relaxed); }
  // The current record of `key`; nullptr when the scene has no MC block there.
  std::shared_ptr<const McRecord> mc_record(BlockKey key) const;
  // Copies the TSDF block; false when there is none.
  bool copy_tsdf_block(BlockKey key, TsdfBlock& out) const;
  std::vector<BlockKey> tsdf_keys() const;
  std::vector<BlockKey> surface_keys() const;
  // Codec payloads every new record gets: the default plus those sessions use.
  void use_codec(codec::CodecId codec, int delta);

  // ---- Sessions ----

  // A fresh session whose set holds every MC block with a surface.
  std::shared_ptr<Session> create_session(const std::string& id, uint64_t peer_id);
  std::shared_ptr<Session> find_session(const std::string& id) const;
  void remove_session(const std::string& id);
  std::vector<std::shared_ptr<Session>> sessions() const;
  // Up to n keys taken out of the session's set by the strategy (visible_first needs a view);
  // the caller holds session.take_mutex().
  std::vector<BlockKey> take_keys(Session& session, size_t n, Strategy strategy, const BlockFrustum* view);
  // Puts keys back into the session's set (resumption).
  void requeue(Session& session, std::span<const BlockKey> keys);
  // Sum of all sessions' set sizes.
  size_t pending_blocks() const;

  // Viewers, the capture source and the messages between them (src/relay.h).
  SceneRelay& relay() { return *relay_; }

  const SceneMetrics& metrics() const { return metrics_; }

 private:
  using TsdfStore = SlotStore<TsdfBlock, 256, 16384>;
  using McSlot = std::atomic<std::shared_ptr<const McRecord>>;
  using McStore = SlotStore<McSlot, 1024, 4096>;

  struct Change {
    BlockKey key;
    std::shared_ptr<const McRecord> record;  // nullptr: the MC block is gone
    uint64_t surface_until = 0;              // for removals: as the record would have had it
  };

  void store_tsdf(BlockKey key, const TsdfBlock& block);
  bool erase_tsdf(BlockKey key);
  const TsdfBlock* find_tsdf(BlockKey key) const;
  // Converts `keys` again and publishes the changed MC blocks; returns how many.
  size_t reconvert(const std::vector<BlockKey>& keys);
  void publish(std::vector<Change>& changes);
  // For a key without MC record: the surface_until of its deleted record, 0 when none.
  uint64_t erased_surface_until(BlockKey key) const;
  void compact_journal();
  // Converts what apply_blocks_deferred left (on the strand).
  void convert_deferred();

  void run_strand();

  const std::string id_;
  ThreadPool& pool_;
  SceneMetrics metrics_;
  std::unique_ptr<SceneStorage> storage_;

  // TSDF: written on the strand under the unique lock; readers off the strand take it shared.
  hashing::HashMap<BlockKey, uint32_t> tsdf_index_;
  TsdfStore tsdf_store_;
  mutable std::shared_mutex tsdf_mutex_;

  // MC: records are replaced atomically; a reader checks the record's key (slots are reused).
  hashing::HashMap<BlockKey, uint32_t> mc_index_;
  McStore mc_store_;
  std::atomic<size_t> surface_blocks_{0};
  std::atomic<uint64_t> model_version_{0};
  std::array<std::atomic<int>, kMcCodecCount> codec_users_{};

  GenerationJournal journal_;
  // Keys whose MC record was deleted while it (had) had a surface -> that record's
  // surface_until; written by publish(), read by reconvert(), both on the strand.
  std::unordered_map<uint64_t, uint64_t> erased_surface_until_;

  // Publishing and session creation exclude each other, so that a new session either sees a
  // change in the maps or gets its key inserted (and its base version is right for both).
  std::mutex publish_mutex_;
  mutable std::mutex sessions_mutex_;
  std::map<std::string, std::shared_ptr<Session>> sessions_;

  SourceSequences applied_;
  SourceSequences durable_;

  mutable std::mutex state_mutex_;
  SceneState state_;
  CaptureInfo logged_capture_;  // strand
  // Strand: MC blocks whose TSDF blocks were stored by apply_blocks_deferred and that are not
  // converted yet (sorted, unique); the largest key stored in this ascending run.
  std::vector<BlockKey> deferred_;
  std::optional<BlockKey> deferred_high_;
  bool deferred_in_order_ = true;
  Clock::time_point arrival_touched_;
  std::atomic<bool> retired_{false};

  std::atomic<bool> snapshot_running_{false};
  uint64_t snapshot_version_ = 0;  // strand
  std::mutex snapshot_mutex_;
  std::condition_variable snapshot_done_;
  std::thread snapshot_thread_;

  std::mutex strand_mutex_;
  std::condition_variable strand_idle_;
  std::deque<std::function<void()>> strand_jobs_;
  bool strand_running_ = false;

  std::unique_ptr<SceneRelay> relay_;
};

}  // namespace slamcast::model_server
