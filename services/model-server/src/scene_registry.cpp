#include "slamcast/model_server/scene_registry.h"

#include <chrono>

#include <spdlog/spdlog.h>

#include "relay.h"
#include "slamcast/codec/block_batch.h"

namespace slamcast::model_server {
namespace fs = std::filesystem;
namespace {

// The newest modification time of the directory's files, ns since the Unix epoch (0 when none):
// the revision of a scene stored before revisions were.
uint64_t newest_write(const fs::path& dir) {
  fs::file_time_type newest = fs::file_time_type::min();
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const auto time = entry.last_write_time(ec);
    if (!ec && time > newest) newest = time;
  }
  if (newest == fs::file_time_type::min()) return 0;
  const auto system = std::chrono::file_clock::to_sys(newest);
  return static_cast<uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(system.time_since_epoch()).count());
}

}  // namespace

SceneRegistry::SceneRegistry(const ServerConfig& config, ThreadPool& pool, ServerMetrics& metrics)
    : config_(config), pool_(pool), metrics_(metrics) {}

SceneRegistry::~SceneRegistry() = default;

std::shared_ptr<Scene> SceneRegistry::make_scene(const SceneMeta& meta) {
  SceneOptions options;
  options.default_codec = config_.compress_once ? config_.codec : codec::CodecId::kMcCompact;
  return std::make_shared<Scene>(meta, options, pool_, metrics_.scene(meta.scene_id));
}

void SceneRegistry::recover(const std::function<uint64_t()>& next_peer_id) {
  if (config_.data_dir.empty()) return;
  const fs::path root = fs::path(config_.data_dir) / "scenes";
  std::error_code ec;
  fs::create_directories(root, ec);
  if (ec) throw Error(ErrorCode::kUnavailable, "cannot create " + root.string() + ": " + ec.message());
  // Scenes that moved away and whose deletion a crash interrupted.
  fs::remove_all(fs::path(config_.data_dir) / "trash", ec);
  for (const auto& entry : fs::directory_iterator(root)) {
    if (!entry.is_directory() || !fs::exists(entry.path() / "scene.meta")) continue;
    const SceneMeta meta = SceneStorage::read_meta(entry.path());
    if (meta.scene_id != entry.path().filename().string()) {
      throw Error(ErrorCode::kDataLoss, entry.path().string() + " holds scene '" + meta.scene_id + "'");
    }
    auto scene = make_scene(meta);
    SourceSequences applied;
    CaptureInfo capture;
    RecoveryVisitor visitor;
    visitor.snapshot_sources = [&](const SourceSequences& sources) { applied = sources; };
    visitor.snapshot_state = [&](const SceneState& state) { scene->restore_state(state); };
    visitor.snapshot_capture = [&](const CaptureInfo& stored) { capture = stored; };
    visitor.snapshot_blocks = [&](std::vector<BlockKey>& keys, std::vector<TsdfBlock>& blocks) {
      scene->restore_blocks(keys, blocks);
    };
    visitor.record = [&](LogRecord& record) {
      if (record.type == LogRecord::Type::kState) {
        scene->restore_state(record.state);
        return;
      }
      if (record.type == LogRecord::Type::kCapture) {
        capture = record.capture;
        return;
      }
      uint64_t& sequence = applied[record.source_id];
      if (record.sequence <= sequence) return;  // the snapshot has it
      if (record.type == LogRecord::Type::kBlocks) {
        codec::TsdfBatch batch;
        try {
          batch = codec::decode_tsdf_batch(record.batch, codec::DecodeLimits{Scene::kMaxBlocksPerBatch});
        } catch (const Error& e) {
          throw Error(ErrorCode::kDataLoss, "scene " + meta.scene_id + ": a logged batch does not decode: " + e.what());
        }
        scene->restore_blocks(batch.keys, batch.blocks);
      } else if (record.type == LogRecord::Type::kRemoval) {
        scene->restore_removal(record.keys);
      }
      sequence = record.sequence;
    };
    RecoveryReport report;
    auto storage = SceneStorage::open(entry.path(), visitor, &report);
    scene->applied_sequences() = applied;
    scene->durable_sequences() = applied;
    scene->rebuild_mc();
    scene->restore_capture(capture, next_peer_id());
    scene->attach_storage(std::move(storage));
    if (!report.state_found && scene->tsdf_block_count() > 0) {
      // Stored before scenes had revisions: stamped with its last write, once.
      SceneState state = scene->state();
      state.revision = newest_write(entry.path());
      scene->change_state(state);
      scene->storage()->sync();
    }
    if (scene->arriving()) scene->relay().send_viewers_away(kSceneArriving);
    spdlog::info("scene {}: recovered {} TSDF blocks ({} from snapshot {}, then {} log records{})", meta.scene_id,
                 scene->tsdf_block_count(), report.snapshot_blocks, report.snapshot_segment, report.records,
                 report.dropped_bytes ? ", " + std::to_string(report.dropped_bytes) + " torn bytes dropped" : "");
    std::lock_guard lock(mutex_);
    scenes_[meta.scene_id] = scene;
  }
  metrics_.scenes.Set(static_cast<double>(scenes_.size()));
}

std::shared_ptr<Scene> SceneRegistry::find(const std::string& id) const {
  std::lock_guard lock(mutex_);
  const auto it = scenes_.find(id);
  return it == scenes_.end() ? nullptr : it->second;
}

std::shared_ptr<Scene> SceneRegistry::get_or_create(const SceneMeta& meta, bool arriving) {
  std::lock_guard lock(mutex_);
  if (const auto it = scenes_.find(meta.scene_id); it != scenes_.end()) return it->second;
  auto scene = make_scene(meta);
  if (!config_.data_dir.empty()) {
    scene->attach_storage(SceneStorage::create(fs::path(config_.data_dir) / "scenes" / meta.scene_id, meta));
  }
  if (arriving) {
    // Not yet shared: nobody may see the empty scene a handoff is about to fill.
    SceneState state = scene->state();
    state.arriving = true;
    scene->change_state(state);
  }
  scenes_[meta.scene_id] = scene;
  moved_.erase(meta.scene_id);
  metrics_.scenes.Set(static_cast<double>(scenes_.size()));
  spdlog::info("scene {}: created (voxel size {} m, truncation {} m)", meta.scene_id, meta.voxel_size, meta.truncation);
  return scene;
}

void SceneRegistry::remove(const std::shared_ptr<Scene>& scene) {
  fs::path trash;
  {
    std::lock_guard lock(mutex_);
    const auto it = scenes_.find(scene->id());
    if (it == scenes_.end() || it->second != scene) return;
    if (scene->storage() != nullptr) {
      // The rename, under the lock, makes room for a scene of the same id at once.
      const fs::path dir = scene->storage()->dir();
      trash = fs::path(config_.data_dir) / "trash" / (scene->id() + "." + std::to_string(++trashed_));
      std::error_code ec;
      fs::create_directories(trash.parent_path(), ec);
      fs::rename(dir, trash, ec);
      if (ec) {
        // Deleted where it is, then; what cannot be deleted is recovered at the next start and
        // handed off (refused: the owner holds it) again.
        spdlog::error("scene {}: cannot move {} to {}: {}; deleting it in place", scene->id(), dir.string(),
                      trash.string(), ec.message());
        trash.clear();
        fs::remove_all(dir, ec);
        if (ec) spdlog::error("scene {}: cannot delete {}: {}", scene->id(), dir.string(), ec.message());
      } else {
        try {
          SceneStorage::sync_directory(dir.parent_path());
        } catch (const Error& e) {
          spdlog::warn("scene {}: {}", scene->id(), e.what());
        }
      }
    }
    scenes_.erase(it);
    moved_[scene->id()] = Clock::now();
    metrics_.scenes.Set(static_cast<double>(scenes_.size()));
  }
  if (!trash.empty()) {
    std::error_code ec;
    fs::remove_all(trash, ec);
    if (ec) spdlog::warn("scene {}: cannot delete {}: {}", scene->id(), trash.string(), ec.message());
  }
}

bool SceneRegistry::moved_away(const std::string& id) const {
  std::lock_guard lock(mutex_);
  return moved_.count(id) != 0;
}

void SceneRegistry::expire_moved(Clock::time_point now, Clock::duration moved_ttl) {
  std::lock_guard lock(mutex_);
  std::erase_if(moved_, [&](const auto& entry) { return now - entry.second > moved_ttl; });
}

std::vector<std::shared_ptr<Scene>> SceneRegistry::all() const {
  std::lock_guard lock(mutex_);
  std::vector<std::shared_ptr<Scene>> out;
  for (const auto& [id, scene] : scenes_) out.push_back(scene);
  return out;
}

void SceneRegistry::flush() {
  for (const auto& scene : all()) {
    scene->drain();
    scene->wait_snapshot();
    if (scene->storage() != nullptr) {
      try {
        scene->storage()->sync();
      } catch (const std::exception& e) {
        spdlog::error("scene {}: {}", scene->id(), e.what());
      }
    }
  }
}

}  // namespace slamcast::model_server
