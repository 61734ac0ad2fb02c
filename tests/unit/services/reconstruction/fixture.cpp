#include "fixture.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <stdexcept>
#include <string_view>

#include "slamcast/dataset/layout.h"

namespace slamcast::test {

std::filesystem::path data_dir() {
  if (const char* env = std::getenv("SLAMCAST_DATA_DIR"); env && *env) return env;
  return std::filesystem::path(SLAMCAST_SOURCE_DIR) / ".." / "shared" / "data";
}

std::filesystem::path seven_scenes() { return data_dir() / "7scenes-300"; }

size_t scaled_frames(size_t frames) {
  const char* scale = std::getenv("SLAMCAST_TEST_SCALE");
  if (scale == nullptr || std::string_view(scale) != "small") return frames;
  return std::max<size_t>(frames / 4, 2);
}

std::unique_ptr<capture::FrameFeed> seven_scenes_feed(size_t count, size_t stride) {
  dataset::DatasetOptions slice;
  slice.count = count;
  slice.stride = stride;
  return capture::open_dataset_feed(seven_scenes(), slice);
}

void Reports::add(const reconstruction::SessionReport& report) {
  {
    std::lock_guard lock(mutex_);
    reports_[report.session_id] = report;
  }
  cv_.notify_all();
}

std::optional<reconstruction::SessionReport> Reports::wait(const std::string& session_id,
                                                           std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  if (!cv_.wait_for(lock, timeout, [&] { return reports_.count(session_id) != 0; })) return std::nullopt;
  return reports_.at(session_id);
}

size_t Reports::size() {
  std::lock_guard lock(mutex_);
  return reports_.size();
}

reconstruction::ReconstructionConfig reconstruction_config(int model_server_port, Reports& reports,
                                                           const std::string& device) {
  reconstruction::ReconstructionConfig config;
  config.flags.server.listen = "127.0.0.1:0";
  config.flags.server.announce = false;
  config.flags.metrics_listen = "127.0.0.1:0";
  config.flags.server.drain_timeout = std::chrono::seconds(2);
  config.model_server = "127.0.0.1:" + std::to_string(model_server_port);
  config.device = device;
  config.voxel_size = 0.01f;
  config.pool_blocks = 1u << 16;
  config.report_blocks = true;
  config.reconnect_max = std::chrono::milliseconds(500);
  config.on_session_done = [&reports](const reconstruction::SessionReport& r) { reports.add(r); };
  return config;
}

TsdfMap model_server_blocks(model_server::ModelServer& server, const std::string& scene) {
  TsdfMap out;
  auto s = server.scenes().find(scene);
  if (!s) return out;
  s->drain();
  for (BlockKey key : s->tsdf_keys()) {
    TsdfBlock block;
    if (s->copy_tsdf_block(key, block)) out[key.packed()] = block;
  }
  return out;
}

TsdfMap to_map(const std::vector<fusion::BlockRecord>& blocks) {
  TsdfMap out;
  for (const auto& record : blocks) out[record.key.packed()] = record.block;
  return out;
}

ModelServerProcess::ModelServerProcess(std::string data_dir, int port) : data_dir_(std::move(data_dir)), port_(port) {}

void ModelServerProcess::start() {
  process_ = std::make_unique<Subprocess>(std::vector<std::string>{
      SLAMCAST_MODEL_SERVER_BINARY, "--listen", "127.0.0.1:" + std::to_string(port_), "--metrics-listen", "",
      "--model-data-dir", data_dir_, "--log-level", "warn", "--worker-threads", "2"});
  if (!process_->wait_for_line("listening on")) throw std::runtime_error("the model server did not start");
}

void ModelServerProcess::kill() {
  if (!process_) return;
  process_->signal(SIGKILL);
  process_->wait();
  process_.reset();
}

void ModelServerProcess::stop() {
  if (!process_) return;
  process_->signal(SIGTERM);
  process_->wait(std::chrono::seconds(30));
  process_.reset();
}

int free_port() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = 0;
  if (bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0) {
    close(fd);
    throw std::runtime_error("bind failed");
  }
  socklen_t length = sizeof address;
  getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length);
  close(fd);
  return ntohs(address.sin_port);
}

capture::PlayOptions fast_play(const std::string& scene, float voxel) {
  capture::PlayOptions options;
  options.scene_id = scene;
  options.rate = 0;
  options.voxel_size = voxel;
  options.complete_timeout = std::chrono::seconds(60);
  return options;
}

}  // namespace slamcast::test
