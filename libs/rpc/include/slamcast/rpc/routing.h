#pragma once
// Which replica owns a scene. Consistent hashing over the backend addresses, shared by every
// component that routes by scene id (the gateway for Explore and Capture, the reconstruction
// service for Ingest), so all of them pick the same model server for a scene; adding or
// removing a replica moves only the scenes that replica gains or loses.
//
// Backends are a static list ("HOST:PORT,HOST:PORT"), a DNS name ("dns:///NAME:PORT", e.g. a
// Kubernetes headless service) whose address records are the replicas, or a file
// ("file:PATH", e.g. a mounted ConfigMap) listing HOST:PORT entries (separated by commas,
// blanks or newlines; '#' starts a comment); names and files are re-read periodically.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include <grpcpp/channel.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/client.h"

namespace slamcast::rpc {

struct BackendSpec {
  std::vector<std::string> addresses;  // the static list
  std::string dns_host;                // or: every address of this name
  int dns_port = 0;
  std::string file;                    // or: the entries of this file
  bool uses_dns() const { return !dns_host.empty(); }
  bool uses_file() const { return !file.empty(); }
  // Whether the addresses can change (and are re-resolved).
  bool refreshable() const { return uses_dns() || uses_file(); }
};

// "HOST:PORT[,HOST:PORT...]", "dns:///NAME:PORT" or "file:PATH"; throws Error(kInvalidArgument).
BackendSpec parse_backend_spec(std::string_view text);

// The addresses a spec stands for now, sorted and without duplicates: the static list, one
// "IP:PORT" per address record of the name, or the file's entries. Throws Error(kUnavailable)
// when the name does not resolve (or resolves to nothing) or the file cannot be read or lists
// nothing, Error(kInvalidArgument) for a malformed entry of the file.
std::vector<std::string> resolve_backends(const BackendSpec& spec);

// 64-bit FNV-1a followed by the splitmix64 finalizer: the same value on every machine and
// build, which routing needs (std::hash guarantees neither).
uint64_t stable_hash(std::string_view text);

class HashRing {
 public:
  static constexpr int kDefaultPointsPerBackend = 160;

  // Duplicates are dropped and the order of `backends` does not matter.
  explicit HashRing(std::vector<std::string> backends, int points_per_backend = kDefaultPointsPerBackend);

  // The backend that owns `key` (a scene id); throws Error(kUnavailable) when the ring is empty.
  const std::string& owner(std::string_view key) const;

  const std::vector<std::string>& backends() const { return backends_; }  // sorted
  bool empty() const { return backends_.empty(); }

 private:
  std::vector<std::string> backends_;
  std::vector<std::pair<uint64_t, uint32_t>> points_;  // (hash, backend index), sorted
};

// The current ring of a spec. Static specs resolve once; DNS and file specs are resolved again
// every `resolve_interval` on a background thread (a failed or empty resolution keeps the last
// ring), so owner() never blocks on DNS. Thread-safe.
class BackendDirectory {
 public:
  // Resolves once before returning; throws what resolve_backends throws.
  BackendDirectory(BackendSpec spec, std::chrono::milliseconds resolve_interval);
  ~BackendDirectory();
  BackendDirectory(const BackendDirectory&) = delete;
  BackendDirectory& operator=(const BackendDirectory&) = delete;

  std::shared_ptr<const HashRing> ring() const;
  std::string owner(std::string_view scene) const { return ring()->owner(scene); }
  // Resolves now; returns whether the ring changed.
  bool refresh();
  // Called (on the resolver thread) after the ring changed.
  void on_change(std::function<void(const HashRing&)> callback);

 private:
  void resolve_loop();

  const BackendSpec spec_;
  const std::chrono::milliseconds interval_;
  mutable std::mutex mutex_;
  std::condition_variable stop_cv_;
  bool stopping_ = false;
  std::shared_ptr<const HashRing> ring_;
  std::function<void(const HashRing&)> on_change_;
  std::thread resolver_;
};

// A BackendDirectory whose spec may not resolve yet (a DNS name before its first pod is ready,
// a ConfigMap not yet mounted): the constructor resolves once, and unless that error is final
// keeps trying every resolve interval (at least 100 ms) on a background thread until it resolves,
// then keeps the directory. What differs between users (which errors are final, what is logged,
// what a new directory is given before and after it is published) are the hooks. Thread-safe.
class RetryingDirectory {
 public:
  struct Hooks {
    // Whether an error of the first resolution is final: the constructor rethrows it. Unset:
    // every error is retried.
    std::function<bool(const Error&)> is_final;
    // Each is optional. `unresolved`: the first resolution failed and will be retried;
    // `retry_failed`: a retry failed; `resolved_late`: a retry resolved (before `prepare`).
    std::function<void(const Error&)> unresolved;
    std::function<void(const Error&)> retry_failed;
    std::function<void(const BackendDirectory&)> resolved_late;
    // Called with a directory before current() returns it (its on_change is set here), then
    // after; on the constructing thread or the retry thread.
    std::function<void(BackendDirectory&)> prepare;
    std::function<void()> adopted;
  };

  // Rethrows the first resolution's error when `hooks.is_final` says it is final.
  RetryingDirectory(BackendSpec spec, std::chrono::milliseconds resolve_interval, Hooks hooks);
  // Stops retrying and drops the directory (joining its resolver, so no hook runs afterwards
  // unless someone else still holds current()'s result).
  ~RetryingDirectory();
  RetryingDirectory(const RetryingDirectory&) = delete;
  RetryingDirectory& operator=(const RetryingDirectory&) = delete;

  // nullptr until the spec was resolved once.
  std::shared_ptr<BackendDirectory> current() const;
  const BackendSpec& spec() const { return spec_; }

 private:
  void adopt(std::unique_ptr<BackendDirectory> directory);
  void retry_loop();

  const BackendSpec spec_;
  const std::chrono::milliseconds interval_;
  const Hooks hooks_;
  mutable std::mutex mutex_;
  std::condition_variable stop_cv_;
  bool stopping_ = false;
  std::shared_ptr<BackendDirectory> directory_;
  std::thread retry_;
};

// One channel per backend address, created on first use with the given options (target
// replaced). The TLS files are read once, by the constructor, which throws what make_channel
// throws. Thread-safe.
class ChannelPool {
 public:
  explicit ChannelPool(ChannelOptions options) : maker_(std::move(options)) {}

  std::shared_ptr<grpc::Channel> get(const std::string& address);
  // Drops the channels of addresses not in `addresses` (after a ring change).
  void retain(const std::vector<std::string>& addresses);
  size_t size() const;

 private:
  const ChannelMaker maker_;
  mutable std::mutex mutex_;
  std::map<std::string, std::shared_ptr<grpc::Channel>> channels_;
};

}  // namespace slamcast::rpc
