#pragma once
// Test support for the reconstruction service: a model server (in-process or the binary as a
// child process) and a reconstruction service in-process on loopback, the session reports it
// delivers, 7-Scenes feeds and model comparison.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <grpcpp/channel.h>

#include "slamcast/capture/player.h"
#include "slamcast/model_server/server.h"
#include "slamcast/reconstruction/server.h"
#include "support.h"
#include "test_support.h"

namespace slamcast::test {

// `frames`, or a quarter of them (at least 2) with SLAMCAST_TEST_SCALE=small (ThreadSanitizer).
size_t scaled_frames(size_t frames);

// $SLAMCAST_DATA_DIR or ../shared/data beside the checkout.
std::filesystem::path data_dir();
std::filesystem::path seven_scenes();
// The first `count` frames of 7scenes-300 (every `stride`-th).
std::unique_ptr<capture::FrameFeed> seven_scenes_feed(size_t count, size_t stride = 1);

// Collects the reports of finished sessions.
class Reports {
 public:
  void add(const reconstruction::SessionReport& report);
  // Waits for the report of `session_id`.
  std::optional<reconstruction::SessionReport> wait(const std::string& session_id,
                                                    std::chrono::milliseconds timeout = std::chrono::seconds(60));
  size_t size();

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::map<std::string, reconstruction::SessionReport> reports_;
};

// A reconstruction service on 127.0.0.1 (free port, /metrics on a free port, not announcing)
// that reports every session to `reports`, final model included.
reconstruction::ReconstructionConfig reconstruction_config(int model_server_port, Reports& reports,
                                                           const std::string& device = "cpu");

// The model server's TSDF blocks of a scene.
TsdfMap model_server_blocks(model_server::ModelServer& server, const std::string& scene);
TsdfMap to_map(const std::vector<fusion::BlockRecord>& blocks);

// slamcast-model-server as a child process with a data directory, on a fixed port.
class ModelServerProcess {
 public:
  ModelServerProcess(std::string data_dir, int port);
  void start();
  void kill();  // SIGKILL: nothing is flushed beyond what was made durable
  void stop();  // SIGTERM and wait
  int port() const { return port_; }

 private:
  std::string data_dir_;
  int port_;
  std::unique_ptr<Subprocess> process_;
};

// Holds frames from position `hold` on back until release(), so that resets and ring changes
// find the pipeline between frames.
class HeldFeed final : public capture::FrameFeed {
 public:
  HeldFeed(std::unique_ptr<capture::FrameFeed> feed, size_t hold) : feed_(std::move(feed)), hold_(hold) {}
  size_t size() const override { return feed_->size(); }
  v1::CaptureHello hello() const override { return feed_->hello(); }
  bool has_poses() const override { return feed_->has_poses(); }
  v1::RgbdFrame frame(size_t i, bool with_pose) const override {
    {
      std::unique_lock lock(mutex_);
      released_cv_.wait(lock, [&] { return i < hold_; });
    }
    return feed_->frame(i, with_pose);
  }
  // Lets the frames before `hold` go (all of them by default).
  void release(size_t hold = SIZE_MAX) {
    std::lock_guard lock(mutex_);
    hold_ = hold;
    released_cv_.notify_all();
  }

 private:
  std::unique_ptr<capture::FrameFeed> feed_;
  mutable std::mutex mutex_;
  mutable std::condition_variable released_cv_;
  size_t hold_;
};

// A free TCP port on 127.0.0.1 (bound and released).
int free_port();

capture::PlayOptions fast_play(const std::string& scene, float voxel = 0.01f);

}  // namespace slamcast::test
