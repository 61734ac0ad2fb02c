#include "slamcast/reconstruction/server.h"

#include <condition_variable>
#include <fstream>
#include <iterator>
#include <map>
#include <optional>
#include <random>
#include <thread>

#include <spdlog/spdlog.h>

#include "capture_stream.h"
#include "gpu_inventory.h"
#include "metrics.h"
#include "session.h"
#include "slamcast/core/device.h"
#include "slamcast/reconstruction/placement.h"
#include "slamcast/rpc/routing.h"
#include "slamcast/rpc/scene_id.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/tls.h"
#include "slamcast/v1/capture.grpc.pb.h"

namespace slamcast::reconstruction {
namespace {

constexpr auto kHousekeepingInterval = std::chrono::milliseconds(250);
constexpr size_t kMaxDeviceName = 256;

std::string read_setting_file(const std::string& path, const char* flag) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::kInvalidArgument, std::string(flag) + ": cannot read " + path);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

std::string new_session_id() {
  // 128 bits from the OS generator.
  std::random_device device;
  static constexpr char kHex[] = "0123456789abcdef";
  std::string id;
  for (int word = 0; word < 4; ++word) {
    uint32_t bits = device();
    for (int i = 0; i < 8; ++i, bits >>= 4) id.push_back(kHex[bits & 15]);
  }
  return id;
}

class CaptureService final : public v1::Capture::CallbackService {
 public:
  explicit CaptureService(SessionHost& host) : host_(host) {}
  grpc::ServerBidiReactor<v1::CaptureRequest, v1::CaptureResponse>* Stream(grpc::CallbackServerContext* context) override {
    auto stream = rpc::start_stream<CaptureStream>(context, host_);
    streams_.add(stream);
    return stream.get();
  }
  rpc::StreamRegistry<CaptureStream>& streams() { return streams_; }

 private:
  SessionHost& host_;
  rpc::StreamRegistry<CaptureStream> streams_;
};

}  // namespace

struct ReconstructionServer::Impl final : SessionHost {
  explicit Impl(ReconstructionConfig c)
      : cfg(std::move(c)), metrics(registry), channels(channel_options(cfg)), service(*this) {
    model_servers = std::make_unique<rpc::BackendDirectory>(rpc::parse_backend_spec(cfg.model_server),
                                                            cfg.resolve_interval);
    model_servers->on_change([this](const rpc::HashRing& ring) { follow_ring(ring); });
    if (cfg.device != "cpu") {
      if (cuda_available()) {
        set_cuda_wait(parse_cuda_wait(cfg.cuda_wait));
        gpus = probe_gpus(cfg.gpu_reserve_bytes);
        placement = std::make_unique<GpuPlacement>(gpus);
      }
      if (gpus.empty() && cfg.device == "cuda") {
        throw Error(ErrorCode::kUnavailable, "--device cuda, but no usable CUDA device was found");
      }
    }
  }

  // Validates the settings first: the channels are the first thing built from them.
  static rpc::ChannelOptions channel_options(const ReconstructionConfig& config) {
    config.validate();
    rpc::ChannelOptions options;
    options.max_reconnect_backoff = std::chrono::seconds(2);
    config.model_server_tls.apply_to(options, "--model-server");
    options.tls_reload_interval = config.flags.server.tls_reload_interval;
    if (!config.model_server_token_file.empty()) {
      options.bearer_token = read_setting_file(config.model_server_token_file, "--model-server-token-file");
      // A token is one line; what editors and `echo` add around it is not part of it.
      const auto first = options.bearer_token.find_first_not_of(" \t\r\n");
      const auto last = options.bearer_token.find_last_not_of(" \t\r\n");
      options.bearer_token = first == std::string::npos ? "" : options.bearer_token.substr(first, last - first + 1);
      if (options.bearer_token.empty()) {
        throw Error(ErrorCode::kInvalidArgument, "--model-server-token-file " + config.model_server_token_file + " is empty");
      }
    }
    return options;
  }

  const ReconstructionConfig& config() const override { return cfg; }
  std::shared_ptr<CaptureSession> open_session(const v1::CaptureHello& hello) override;
  // The model-server ring changed (on the resolver thread): sessions whose scene has another
  // owner now move there.
  void follow_ring(const rpc::HashRing& ring);
  void housekeeping_loop();
  // Removes sessions that are done, giving back their GPU memory.
  void reap();

  ReconstructionConfig cfg;
  rpc::Metrics registry;
  ServiceMetrics metrics;
  std::unique_ptr<rpc::BackendDirectory> model_servers;
  rpc::ChannelPool channels;
  std::vector<GpuCapacity> gpus;
  std::unique_ptr<GpuPlacement> placement;
  CaptureService service;
  std::optional<rpc::MetricsExposer> exposer;
  std::unique_ptr<rpc::ServerRunner> runner;

  mutable std::mutex mutex;
  std::condition_variable changed;
  std::map<std::string, std::shared_ptr<CaptureSession>> sessions;
  std::map<std::string, std::string> scene_owner;  // scene -> session id
  bool stopping = false;
  std::thread housekeeper;
};

std::shared_ptr<CaptureSession> ReconstructionServer::Impl::open_session(const v1::CaptureHello& hello) {
  rpc::require_valid_scene_id(hello.scene_id());
  reap();  // a session of this scene that just finished must not count
  if (hello.device_name().size() > kMaxDeviceName) {
    throw Error(ErrorCode::kInvalidArgument, "hello.device_name is longer than 256 bytes");
  }
  SessionParams params;
  params.id = new_session_id();
  params.hello = hello;
  fusion::FusionOptions defaults;
  params.camera = camera_from_hello(hello, defaults.min_depth, defaults.max_depth);
  const auto& options = hello.options();
  fusion::FusionOptions& f = params.fusion;
  f.voxel_size = options.voxel_size() != 0 ? options.voxel_size() : cfg.voxel_size;
  if (!(f.voxel_size >= ReconstructionConfig::kMinVoxelSize && f.voxel_size <= ReconstructionConfig::kMaxVoxelSize)) {
    throw Error(ErrorCode::kInvalidArgument, "options.voxel_size must be in [0.002, 0.05] metres");
  }
  const float default_truncation =
      cfg.truncation > 0 ? cfg.truncation : ReconstructionConfig::kDefaultTruncationVoxels * f.voxel_size;
  f.truncation = options.truncation_distance() != 0 ? options.truncation_distance() : default_truncation;
  if (!(f.truncation >= 2 * f.voxel_size && f.truncation <= 1.0f)) {
    throw Error(ErrorCode::kInvalidArgument, "options.truncation_distance must be in [2 voxel sizes, 1 metre]");
  }
  f.min_depth = params.camera.depth_min;
  f.max_depth = params.camera.depth_max;
  f.pool_blocks = cfg.pool_blocks;
  f.validate();

  std::lock_guard lock(mutex);
  if (stopping) throw Error(ErrorCode::kUnavailable, "the service is shutting down");
  if (scene_owner.count(hello.scene_id()) != 0) {
    throw Error(ErrorCode::kAlreadyExists, "scene '" + hello.scene_id() + "' is being captured by another session");
  }
  if (sessions.size() >= cfg.max_sessions) {
    throw Error(ErrorCode::kResourceExhausted,
                "this service runs its maximum of " + std::to_string(cfg.max_sessions) + " capture sessions");
  }
  if (placement) {
    params.gpu_bytes = session_gpu_bytes(cfg.pool_blocks);
    params.cuda_device = placement->place(params.gpu_bytes);
    if (!params.cuda_device) {
      throw Error(ErrorCode::kResourceExhausted, "no GPU has memory for another capture session");
    }
    f.backend = Backend::kCuda;
    f.cuda_device = *params.cuda_device;
    params.cpu_fallback = cfg.device == "auto";
  }
  // Under the mutex: a ring change either shows in this owner or finds the session in the map.
  params.model_server_address = model_servers->owner(hello.scene_id());
  params.model_server = channels.get(params.model_server_address);
  auto session = std::make_shared<CaptureSession>(std::move(params), cfg, metrics);
  sessions[session->id()] = session;
  scene_owner[hello.scene_id()] = session->id();
  metrics.sessions.Add({{"device", session->backend()}}).Increment();
  spdlog::info("session {}: scene '{}' from '{}' on {}, voxel {} m", session->id(), hello.scene_id(),
               hello.device_name(), session->backend(), session->params().fusion.voxel_size);
  return session;
}

void ReconstructionServer::Impl::follow_ring(const rpc::HashRing& ring) {
  std::vector<std::pair<std::shared_ptr<CaptureSession>, std::string>> moves;
  {
    std::lock_guard lock(mutex);
    for (const auto& [id, session] : sessions) {
      if (session->done() || ring.empty()) continue;
      std::string owner = ring.owner(session->scene());
      if (owner != session->model_server()) moves.emplace_back(session, std::move(owner));
    }
  }
  for (auto& [session, owner] : moves) {
    if (!session->move_to(owner, channels.get(owner))) {
      spdlog::info("session {}: scene '{}' now belongs to {}, but the capture has delivered everything", session->id(),
                   session->scene(), owner);
    }
  }
  // Old uplinks keep their channels while they leave.
  channels.retain(ring.backends());
}

void ReconstructionServer::Impl::reap() {
  std::vector<std::shared_ptr<CaptureSession>> finished;
  size_t queued = 0;
  uint64_t unacked = 0;
  {
    std::lock_guard lock(mutex);
    for (auto it = sessions.begin(); it != sessions.end();) {
      if (it->second->done()) {
        finished.push_back(it->second);
        scene_owner.erase(it->second->scene());
        it = sessions.erase(it);
      } else {
        queued += it->second->stream_set_size();
        unacked += it->second->unacked_bytes();
        ++it;
      }
    }
  }
  for (const auto& session : finished) {
    if (session->params().cuda_device) placement->release(*session->params().cuda_device, session->params().gpu_bytes);
    // The label it was counted under (sessions placed on a GPU may have fallen back to the CPU).
    metrics.sessions.Add({{"device", backend_label(session->params().cuda_device)}}).Decrement();
    spdlog::info("session {}: finished", session->id());
  }
  metrics.stream_set_blocks.Set(static_cast<double>(queued));
  metrics.unacked_bytes.Set(static_cast<double>(unacked));
  changed.notify_all();
}

void ReconstructionServer::Impl::housekeeping_loop() {
  std::unique_lock lock(mutex);
  while (!stopping) {
    changed.wait_for(lock, kHousekeepingInterval, [&] { return stopping; });
    lock.unlock();
    try {
      reap();
    } catch (const std::exception& e) {
      spdlog::error("housekeeping: {}", e.what());
    }
    lock.lock();
  }
}

ReconstructionServer::ReconstructionServer(ReconstructionConfig config)
    : impl_(std::make_unique<Impl>(std::move(config))) {}

ReconstructionServer::~ReconstructionServer() {
  Impl& s = *impl_;
  s.runner.reset();  // no drain time
  s.model_servers.reset();  // its resolver thread calls follow_ring
  std::vector<std::shared_ptr<CaptureSession>> all;
  {
    std::lock_guard lock(s.mutex);
    s.stopping = true;
    for (auto& [id, session] : s.sessions) all.push_back(session);
  }
  s.changed.notify_all();
  for (auto& session : all) session->stop();
  if (s.housekeeper.joinable()) s.housekeeper.join();
  for (auto& session : all) session->wait_done(std::chrono::seconds(10));
  s.reap();
}

void ReconstructionServer::start() {
  Impl& s = *impl_;
  if (!s.cfg.flags.metrics_listen.empty()) {
    s.exposer.emplace(s.cfg.flags.metrics_listen, s.registry.registry(), s.cfg.flags.server.announce);
  }
  s.runner = std::make_unique<rpc::ServerRunner>(s.cfg.flags.server, &s.registry);
  s.runner->add_service(&s.service, v1::Capture::service_full_name());
  s.runner->start();
  s.housekeeper = std::thread([&s] { s.housekeeping_loop(); });
  spdlog::info("fusion on {}", device_summary());
}

int ReconstructionServer::port() const { return impl_->runner ? impl_->runner->port() : 0; }
int ReconstructionServer::metrics_port() const { return impl_->exposer ? impl_->exposer->port() : 0; }

void ReconstructionServer::shutdown() {
  Impl& s = *impl_;
  // Capture calls may run until the drain deadline; the sessions they leave behind get the
  // same time again to deliver their blocks.
  if (s.runner) s.runner->shutdown();
  const auto deadline = std::chrono::steady_clock::now() + s.cfg.flags.server.drain_timeout;
  std::vector<std::shared_ptr<CaptureSession>> all;
  {
    std::lock_guard lock(s.mutex);
    for (auto& [id, session] : s.sessions) all.push_back(session);
  }
  for (auto& session : all) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (!session->wait_done(std::max(left, std::chrono::milliseconds(0)))) {
      spdlog::warn("session {}: stopped before the model server had every block", session->id());
      session->stop();
      session->wait_done(std::chrono::seconds(10));
    }
  }
  {
    std::lock_guard lock(s.mutex);
    s.stopping = true;
  }
  s.changed.notify_all();
  if (s.housekeeper.joinable()) s.housekeeper.join();
  s.reap();
}

int ReconstructionServer::run_until_signal() {
  const int signal = impl_->runner->run_until_signal();
  shutdown();
  return signal;
}

size_t ReconstructionServer::active_sessions() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->sessions.size();
}

std::string ReconstructionServer::device_summary() const {
  const Impl& s = *impl_;
  if (!s.placement) return "cpu";
  std::string out = "cuda (";
  for (size_t i = 0; i < s.gpus.size(); ++i) {
    out += (i ? ", " : "") + std::to_string(s.gpus[i].index) + ": " + cuda_device_name(s.gpus[i].index);
  }
  return out + (s.cfg.device == "auto" ? "; cpu when a CUDA pipeline cannot be built)" : ")");
}

const ReconstructionConfig& ReconstructionServer::config() const { return impl_->cfg; }
rpc::Metrics& ReconstructionServer::metrics() { return impl_->registry; }

}  // namespace slamcast::reconstruction
