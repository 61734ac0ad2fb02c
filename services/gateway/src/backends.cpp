#include "slamcast/gateway/backends.h"

#include <algorithm>

#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"

namespace slamcast::gateway {

Backends::Backends(std::string what, std::string_view spec, std::chrono::milliseconds resolve_interval,
                   ConnectionPool::Options connections)
    : what_(std::move(what)), configured_(!spec.empty()), connection_options_(std::move(connections)) {
  if (!configured_) return;
  auto parsed = rpc::parse_backend_spec(spec);
  const std::string source = parsed.uses_file() ? parsed.file : parsed.dns_host;
  rpc::RetryingDirectory::Hooks hooks;
  // A name or backends file may list the replicas later (DNS records, a ConfigMap not yet
  // mounted); a static list, or a file that lists nonsense, will not get better.
  hooks.is_final = [refreshable = parsed.refreshable()](const Error& e) {
    return !refreshable || e.code() != ErrorCode::kUnavailable;
  };
  hooks.unresolved = [this, resolve_interval](const Error& e) {
    spdlog::warn("{} replicas: {}; trying again every {} ms", what_, e.what(), resolve_interval.count());
  };
  hooks.retry_failed = [this](const Error& e) { spdlog::debug("{} replicas: {}", what_, e.what()); };
  hooks.resolved_late = [this, source](const rpc::BackendDirectory&) {
    spdlog::info("{} replicas: {} resolved", what_, source);
  };
  // Connections to replicas that left the ring close once their streams are over; the callback
  // runs on the directory's resolver thread.
  hooks.prepare = [this](rpc::BackendDirectory& directory) {
    directory.on_change([this](const rpc::HashRing& ring) {
      const auto& kept = ring.backends();
      std::lock_guard lock(pools_mutex_);
      std::erase_if(pools_, [&](const auto& entry) { return std::find(kept.begin(), kept.end(), entry.first) == kept.end(); });
    });
  };
  hooks.adopted = [this] {
    std::function<void(bool)> callback;
    {
      std::lock_guard lock(callback_mutex_);
      callback = on_availability_;
    }
    if (callback) callback(true);
  };
  directory_ = std::make_unique<rpc::RetryingDirectory>(std::move(parsed), resolve_interval, std::move(hooks));
}

std::shared_ptr<rpc::BackendDirectory> Backends::directory() const {
  auto directory = directory_ ? directory_->current() : nullptr;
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

bool Backends::available() const { return directory_ && directory_->current() != nullptr; }

void Backends::on_availability(std::function<void(bool)> callback) {
  std::lock_guard lock(callback_mutex_);
  on_availability_ = std::move(callback);
}

}  // namespace slamcast::gateway
