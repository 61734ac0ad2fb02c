#include "slamcast/gateway/backends.h"

#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"

namespace slamcast::gateway {

Backends::Backends(std::string what, std::string_view spec, std::chrono::milliseconds resolve_interval,
                   rpc::ChannelOptions channel_options)
    : what_(std::move(what)),
      configured_(!spec.empty()),
      interval_(resolve_interval),
      channels_(std::move(channel_options)) {
  if (!configured_) return;
  spec_ = rpc::parse_backend_spec(spec);
  try {
    adopt(std::make_unique<rpc::BackendDirectory>(spec_, interval_));
  } catch (const Error& e) {
    if (!spec_.uses_dns()) throw;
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
  // Channels of replicas that left the ring are closed; the callback runs on the directory's
  // resolver thread.
  directory->on_change([this](const rpc::HashRing& ring) { channels_.retain(ring.backends()); });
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
      spdlog::info("{} replicas: {} resolved", what_, spec_.dns_host);
      adopt(std::move(directory));
      return;
    } catch (const Error& e) {
      spdlog::debug("{} replicas: {}", what_, e.what());
    }
    lock.lock();
  }
}

std::string Backends::owner(std::string_view scene) const {
  std::shared_ptr<rpc::BackendDirectory> directory;
  {
    std::lock_guard lock(mutex_);
    directory = directory_;
  }
  if (!configured_) throw Error(ErrorCode::kUnavailable, "this gateway has no " + what_ + " replicas configured");
  if (!directory) throw Error(ErrorCode::kUnavailable, "no " + what_ + " replica is known yet");
  return directory->owner(scene);
}

std::shared_ptr<grpc::Channel> Backends::channel(const std::string& address) { return channels_.get(address); }

bool Backends::available() const {
  std::lock_guard lock(mutex_);
  return directory_ != nullptr;
}

void Backends::on_availability(std::function<void(bool)> callback) {
  std::lock_guard lock(mutex_);
  on_availability_ = std::move(callback);
}

}  // namespace slamcast::gateway
