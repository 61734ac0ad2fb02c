#include "slamcast/rpc/routing.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <sys/socket.h>

#include <algorithm>
#include <fstream>
#include <memory>
#include <sstream>

#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/address.h"

namespace slamcast::rpc {
namespace {

constexpr std::string_view kDnsPrefix = "dns:///";
constexpr std::string_view kFilePrefix = "file:";

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

void sort_unique(std::vector<std::string>& v) {
  std::sort(v.begin(), v.end());
  v.erase(std::unique(v.begin(), v.end()), v.end());
}

std::string checked_backend(std::string_view item) {
  const HostPort hp = parse_host_port(item);
  if (hp.port == 0) throw Error(ErrorCode::kInvalidArgument, "backend '" + std::string(item) + "' needs a port");
  return format_host_port(hp.host, hp.port);
}

// The entries of a backends file: separated by commas, blanks or newlines, '#' to the end of
// the line is a comment.
std::vector<std::string> read_backends_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(ErrorCode::kUnavailable, "cannot read the backends file '" + path + "'");
  std::vector<std::string> addresses;
  std::string line;
  while (std::getline(in, line)) {
    line = line.substr(0, line.find('#'));
    std::replace_if(line.begin(), line.end(), [](char c) { return c == ',' || c == '\t' || c == '\r'; }, ' ');
    std::istringstream items(line);
    std::string item;
    while (items >> item) {
      try {
        addresses.push_back(checked_backend(item));
      } catch (const Error& e) {
        throw Error(ErrorCode::kInvalidArgument, "backends file '" + path + "': " + e.what());
      }
    }
  }
  if (in.bad()) throw Error(ErrorCode::kUnavailable, "cannot read the backends file '" + path + "'");
  sort_unique(addresses);
  if (addresses.empty()) throw Error(ErrorCode::kUnavailable, "the backends file '" + path + "' lists no backends");
  return addresses;
}

}  // namespace

BackendSpec parse_backend_spec(std::string_view text) {
  text = trim(text);
  BackendSpec spec;
  if (text.substr(0, kDnsPrefix.size()) == kDnsPrefix) {
    const HostPort hp = parse_host_port(text.substr(kDnsPrefix.size()));
    if (hp.port == 0) throw Error(ErrorCode::kInvalidArgument, "backend '" + std::string(text) + "' needs a port");
    spec.dns_host = hp.host;
    spec.dns_port = hp.port;
    return spec;
  }
  if (text.substr(0, kFilePrefix.size()) == kFilePrefix) {
    spec.file = std::string(trim(text.substr(kFilePrefix.size())));
    if (spec.file.empty()) throw Error(ErrorCode::kInvalidArgument, "'file:' needs a path");
    return spec;
  }
  size_t start = 0;
  while (start <= text.size()) {
    const size_t comma = text.find(',', start);
    const std::string_view item = trim(text.substr(start, comma == std::string_view::npos ? comma : comma - start));
    if (!item.empty()) spec.addresses.push_back(checked_backend(item));
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  if (spec.addresses.empty()) throw Error(ErrorCode::kInvalidArgument, "no backend addresses given");
  sort_unique(spec.addresses);
  return spec;
}

std::vector<std::string> resolve_backends(const BackendSpec& spec) {
  if (spec.uses_file()) return read_backends_file(spec.file);
  if (!spec.uses_dns()) return spec.addresses;
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  const int rc = getaddrinfo(spec.dns_host.c_str(), nullptr, &hints, &found);
  if (rc != 0) {
    throw Error(ErrorCode::kUnavailable, "cannot resolve '" + spec.dns_host + "': " + gai_strerror(rc));
  }
  std::unique_ptr<addrinfo, decltype(&freeaddrinfo)> guard(found, freeaddrinfo);
  std::vector<std::string> addresses;
  for (const addrinfo* a = found; a != nullptr; a = a->ai_next) {
    char text[INET6_ADDRSTRLEN] = {};
    const void* raw = a->ai_family == AF_INET ? static_cast<const void*>(&reinterpret_cast<sockaddr_in*>(a->ai_addr)->sin_addr)
                                              : static_cast<const void*>(&reinterpret_cast<sockaddr_in6*>(a->ai_addr)->sin6_addr);
    if ((a->ai_family == AF_INET || a->ai_family == AF_INET6) && inet_ntop(a->ai_family, raw, text, sizeof text)) {
      addresses.push_back(format_host_port(text, spec.dns_port));
    }
  }
  sort_unique(addresses);
  if (addresses.empty()) throw Error(ErrorCode::kUnavailable, "'" + spec.dns_host + "' has no addresses");
  return addresses;
}

uint64_t stable_hash(std::string_view text) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : text) {
    h ^= c;
    h *= 0x100000001b3ull;
  }
  h += 0x9e3779b97f4a7c15ull;
  h = (h ^ (h >> 30)) * 0xbf58476d1ce4e5b9ull;
  h = (h ^ (h >> 27)) * 0x94d049bb133111ebull;
  return h ^ (h >> 31);
}

HashRing::HashRing(std::vector<std::string> backends, int points_per_backend) : backends_(std::move(backends)) {
  if (points_per_backend <= 0) throw Error(ErrorCode::kInvalidArgument, "a ring needs points per backend");
  sort_unique(backends_);
  points_.reserve(backends_.size() * static_cast<size_t>(points_per_backend));
  for (uint32_t b = 0; b < backends_.size(); ++b) {
    for (int p = 0; p < points_per_backend; ++p) {
      points_.emplace_back(stable_hash(backends_[b] + "#" + std::to_string(p)), b);
    }
  }
  std::sort(points_.begin(), points_.end());
}

const std::string& HashRing::owner(std::string_view key) const {
  if (points_.empty()) throw Error(ErrorCode::kUnavailable, "no backends");
  const uint64_t h = stable_hash(key);
  auto it = std::lower_bound(points_.begin(), points_.end(), std::make_pair(h, uint32_t{0}));
  if (it == points_.end()) it = points_.begin();
  return backends_[it->second];
}

BackendDirectory::BackendDirectory(BackendSpec spec, std::chrono::milliseconds resolve_interval)
    : spec_(std::move(spec)), interval_(resolve_interval) {
  ring_ = std::make_shared<const HashRing>(resolve_backends(spec_));
  if (spec_.refreshable() && interval_.count() > 0) resolver_ = std::thread([this] { resolve_loop(); });
}

BackendDirectory::~BackendDirectory() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  stop_cv_.notify_all();
  if (resolver_.joinable()) resolver_.join();
}

std::shared_ptr<const HashRing> BackendDirectory::ring() const {
  std::lock_guard lock(mutex_);
  return ring_;
}

void BackendDirectory::on_change(std::function<void(const HashRing&)> callback) {
  std::lock_guard lock(mutex_);
  on_change_ = std::move(callback);
}

bool BackendDirectory::refresh() {
  std::vector<std::string> addresses;
  try {
    addresses = resolve_backends(spec_);
  } catch (const Error& e) {
    spdlog::warn("keeping {} backends: {}", ring()->backends().size(), e.what());
    return false;
  }
  std::function<void(const HashRing&)> callback;
  std::shared_ptr<const HashRing> ring;
  {
    std::lock_guard lock(mutex_);
    if (ring_->backends() == addresses) return false;
    ring_ = std::make_shared<const HashRing>(std::move(addresses));
    ring = ring_;
    callback = on_change_;
  }
  spdlog::info("backends of {} now: {}", spec_.uses_file() ? spec_.file : spec_.dns_host, fmt::join(ring->backends(), ", "));
  if (callback) callback(*ring);
  return true;
}

void BackendDirectory::resolve_loop() {
  std::unique_lock lock(mutex_);
  while (!stop_cv_.wait_for(lock, interval_, [&] { return stopping_; })) {
    lock.unlock();
    refresh();
    lock.lock();
  }
}

RetryingDirectory::RetryingDirectory(BackendSpec spec, std::chrono::milliseconds resolve_interval, Hooks hooks)
    : spec_(std::move(spec)), interval_(resolve_interval), hooks_(std::move(hooks)) {
  try {
    adopt(std::make_unique<BackendDirectory>(spec_, interval_));
  } catch (const Error& e) {
    if (hooks_.is_final && hooks_.is_final(e)) throw;
    if (hooks_.unresolved) hooks_.unresolved(e);
    retry_ = std::thread([this] { retry_loop(); });
  }
}

RetryingDirectory::~RetryingDirectory() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  stop_cv_.notify_all();
  if (retry_.joinable()) retry_.join();
  std::shared_ptr<BackendDirectory> directory;
  {
    std::lock_guard lock(mutex_);
    directory = std::move(directory_);
  }
  directory.reset();  // joins its resolver, which may still call on_change
}

std::shared_ptr<BackendDirectory> RetryingDirectory::current() const {
  std::lock_guard lock(mutex_);
  return directory_;
}

void RetryingDirectory::adopt(std::unique_ptr<BackendDirectory> directory) {
  if (hooks_.prepare) hooks_.prepare(*directory);
  {
    std::lock_guard lock(mutex_);
    directory_ = std::move(directory);
  }
  if (hooks_.adopted) hooks_.adopted();
}

void RetryingDirectory::retry_loop() {
  const auto interval = std::max(interval_, std::chrono::milliseconds(100));
  std::unique_lock lock(mutex_);
  while (!stop_cv_.wait_for(lock, interval, [&] { return stopping_; })) {
    lock.unlock();
    try {
      auto directory = std::make_unique<BackendDirectory>(spec_, interval_);
      if (hooks_.resolved_late) hooks_.resolved_late(*directory);
      adopt(std::move(directory));
      return;
    } catch (const Error& e) {
      if (hooks_.retry_failed) hooks_.retry_failed(e);
    }
    lock.lock();
  }
}

std::shared_ptr<grpc::Channel> ChannelPool::get(const std::string& address) {
  std::lock_guard lock(mutex_);
  auto& channel = channels_[address];
  if (!channel) channel = maker_.make(address);
  return channel;
}

void ChannelPool::retain(const std::vector<std::string>& addresses) {
  std::lock_guard lock(mutex_);
  std::erase_if(channels_, [&](const auto& entry) {
    return std::find(addresses.begin(), addresses.end(), entry.first) == addresses.end();
  });
}

size_t ChannelPool::size() const {
  std::lock_guard lock(mutex_);
  return channels_.size();
}

}  // namespace slamcast::rpc
