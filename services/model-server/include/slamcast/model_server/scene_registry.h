#pragma once
// The scenes a model server holds, by id; with a data directory each scene lives in
// <model-data-dir>/scenes/<scene-id>/ (storage.h) and is recovered at startup.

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

  // Recovers every scene of the data directory (before serving). Error(kDataLoss) when a
  // scene's stored data cannot be read.
  void recover();

  std::shared_ptr<Scene> find(const std::string& id) const;
  // The scene with meta.scene_id; a new one is created (and its directory written) first.
  // Error(kFailedPrecondition) when it exists with another voxel size or truncation.
  std::shared_ptr<Scene> get_or_create(const SceneMeta& meta);
  std::vector<std::shared_ptr<Scene>> all() const;

  // Waits for every scene's queued work and makes its log durable (shutdown).
  void flush();

 private:
  std::shared_ptr<Scene> make_scene(const SceneMeta& meta);

  const ServerConfig& config_;
  ThreadPool& pool_;
  ServerMetrics& metrics_;
  mutable std::mutex mutex_;
  std::map<std::string, std::shared_ptr<Scene>> scenes_;
};

}  // namespace slamcast::model_server
