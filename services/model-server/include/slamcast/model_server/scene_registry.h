#pragma once
// The scenes a model server holds, by id; with a data directory each scene lives in
// <model-data-dir>/scenes/<scene-id>/ (storage.h) and is recovered at startup.

#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "slamcast/core/thread_pool.h"
#include "slamcast/model_server/config.h"
#include "slamcast/model_server/metrics.h"
#include "slamcast/model_server/scene.h"

namespace slamcast::model_server {

class SceneRegistry {
 public:
  SceneRegistry(const ServerConfig& config, ThreadPool& pool, ServerMetrics& metrics);
  ~SceneRegistry();

  // Recovers every scene of the data directory (before serving); a stored capture camera gets
  // the peer id next_peer_id() returns. Error(kDataLoss) when a scene's stored data cannot be
  // read.
  void recover(const std::function<uint64_t()>& next_peer_id);

  std::shared_ptr<Scene> find(const std::string& id) const;
  // The scene with meta.scene_id; a new one is created (and its directory written) first,
  // `arriving` (a handoff's hello: its viewers wait for the whole copy, logged) when asked.
  // An existing scene is returned whatever its voxel size (the Ingest hello decides).
  std::shared_ptr<Scene> get_or_create(const SceneMeta& meta, bool arriving = false);
  std::vector<std::shared_ptr<Scene>> all() const;

  // Forgets a retired scene (its copy moved to its owner): it leaves the map and its
  // directory is deleted (renamed into <data-dir>/trash first, so that a crash never leaves
  // half a scene to recover). Until the scene is created here again, or `moved_ttl` passed,
  // moved_away(id) holds. Nothing happens when `scene` is no longer the one held under its id.
  void remove(const std::shared_ptr<Scene>& scene);
  bool moved_away(const std::string& id) const;
  // Forgets the moves older than the TTL (housekeeping).
  void expire_moved(Clock::time_point now, Clock::duration moved_ttl);

  // Waits for every scene's queued work and makes its log durable (shutdown).
  void flush();

 private:
  std::shared_ptr<Scene> make_scene(const SceneMeta& meta);

  const ServerConfig& config_;
  ThreadPool& pool_;
  ServerMetrics& metrics_;
  mutable std::mutex mutex_;
  std::map<std::string, std::shared_ptr<Scene>> scenes_;
  std::map<std::string, Clock::time_point> moved_;  // scene id -> when it was removed
  uint64_t trashed_ = 0;
};

}  // namespace slamcast::model_server
