#include "slamcast/gateway/backends.h"

#include <algorithm>

#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"

namespace slamcast::gateway {

Backends::Backends(std::string what, std::string_view spec, std::chrono::milliseconds resolve_interval,
                   ConnectionPool::Options connections)
    : what_(std::move(what)),
      configured_(!spec.empty()),
      interval_(resolve_interval),
      connection_options_(std::move(connections)) {
  if (!configured_) return;
  spec_ = rpc::parse_backend_spec(spec);
  try {
    adopt(std::make_unique<rpc::BackendDirectory>(spec_, interval_));
  } catch (const Error& e) {
    // A name or backends file may list the replicas later (DNS records, a ConfigMap not yet
    // mounted); a static list, or a file that lists nonsense, will not get better.
    if (!spec_.refreshable() || e.code() != ErrorCode::kUnavailable) throw;
    spdlog::warn("{} replicas: {}; trying again every {} ms", what_, e.what(), interval_.count());
    retry_ = std::thread([this] { retry_loop(); });
  }
}

Backends::~Backends() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  stop_cv_.notify_all();
  if (retry_.joinable()) retry_.join();
}

void Backends::adopt(std::unique_ptr<rpc::BackendDirectory> directory) {
  // Connections to replicas that left the ring close once their streams are over; the callback
  // runs on the directory's resolver thread.
  directory->on_change([this](const rpc::HashRing& ring) {
    const auto& kept = ring.backends();
    std::lock_guard lock(pools_mutex_);
    std::erase_if(pools_, [&](const auto& entry) { return std::find(kept.begin(), kept.end(), entry.first) == kept.end(); });
  });
  std::function<void(bool)> callback;
  {
    std::lock_guard lock(mutex_);
    directory_ = std::move(directory);
    callback = on_availability_;
  }
  if (callback) callback(true);
}

void Backends::retry_loop() {
  const auto interval = std::max(interval_, std::chrono::milliseconds(100));
  std::unique_lock lock(mutex_);
  while (!stop_cv_.wait_for(lock, interval, [&] { return stopping_; })) {
    lock.unlock();
    try {
      auto directory = std::make_unique<rpc::BackendDirectory>(spec_, interval_);
      spdlog::info("{} replicas: {} resolved", what_, spec_.uses_file() ? spec_.file : spec_.dns_host);
      adopt(std::move(directory));
      return;
    } catch (const Error& e) {
      spdlog::debug("{} replicas: {}", what_, e.what());
    }
    lock.lock();
  }
}

std::shared_ptr<rpc::BackendDirectory> Backends::directory() const {
  std::shared_ptr<rpc::BackendDirectory> directory;
  {
    std::lock_guard lock(mutex_);
    directory = directory_;
  }
  if (!configured_) throw Error(ErrorCode::kUnavailable, "this gateway has no " + what_ + " replicas configured");
  if (!directory) throw Error(ErrorCode::kUnavailable, "no " + what_ + " replica is known yet");
  return directory;
}

std::string Backends::owner(std::string_view scene) const { return directory()->owner(scene); }

std::vector<std::string> Backends::replicas() const { return directory()->ring()->backends(); }

std::shared_ptr<grpc::Channel> Backends::channel(const std::string& address) {
  std::shared_ptr<ConnectionPool> pool;
  {
    std::lock_guard lock(pools_mutex_);
    auto& entry = pools_[address];
    if (!entry) entry = std::make_shared<ConnectionPool>(address, connection_options_);
    pool = entry;
  }
  return pool->lease();
}

bool Backends::available() const {
  std::lock_guard lock(mutex_);
  return directory_ != nullptr;
}

void Backends::on_availability(std::function<void(bool)> callback) {
  std::lock_guard lock(mutex_);
  on_availability_ = std::move(callback);
}

}  // namespace slamcast::gateway
