#include "slamcast/rpc/metrics.h"

#include <array>
#include <iostream>
#include <stdexcept>
#include <string_view>

#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/address.h"

namespace slamcast::rpc {
namespace {

bool ends_with(std::string_view s, std::string_view suffix) {
  return s.size() >= suffix.size() && s.substr(s.size() - suffix.size()) == suffix;
}

void require_name(const std::string& name) {
  constexpr std::string_view prefix = "slamcast_";
  bool ok = name.size() > prefix.size() && name.compare(0, prefix.size(), prefix) == 0;
  for (char c : name) ok = ok && ((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_');
  if (!ok) throw Error(ErrorCode::kInvalidArgument, "metric name '" + name + "' must match slamcast_[a-z0-9_]+");
}

enum class Kind { kCounter, kGauge, kHistogram };

void require_metric_name(const std::string& name, Kind kind) {
  require_name(name);
  const bool total = ends_with(name, "_total");
  if (kind == Kind::kCounter && !total) {
    throw Error(ErrorCode::kInvalidArgument, "counter '" + name + "' must end in _total");
  }
  if (kind != Kind::kCounter && total) {
    throw Error(ErrorCode::kInvalidArgument, "only counters end in _total ('" + name + "')");
  }
  if (kind == Kind::kHistogram) {
    constexpr std::array<std::string_view, 5> units = {"_seconds", "_bytes", "_blocks", "_frames", "_messages"};
    bool has_unit = false;
    for (std::string_view unit : units) has_unit = has_unit || ends_with(name, unit);
    if (!has_unit) {
      throw Error(ErrorCode::kInvalidArgument,
                  "histogram '" + name + "' must end in its unit (_seconds, _bytes, _blocks, _frames, _messages)");
    }
  }
}

void require_labels(const Labels& labels) {
  constexpr std::array<std::string_view, 6> per_client = {"session", "session_id", "client", "peer", "token", "user"};
  for (const auto& [name, value] : labels) {
    bool ok = !name.empty() && !(name[0] >= '0' && name[0] <= '9') && name.compare(0, 2, "__") != 0;
    for (char c : name) ok = ok && ((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_');
    if (!ok) throw Error(ErrorCode::kInvalidArgument, "label name '" + name + "' must match [a-z_][a-z0-9_]*");
    for (std::string_view banned : per_client) {
      if (name == banned) {
        throw Error(ErrorCode::kInvalidArgument,
                    "label '" + name + "' would make one series per session or client; aggregate instead");
      }
    }
  }
}

template <class Builder>
auto& register_family(Builder&& builder, prometheus::Registry& registry, const std::string& name) {
  try {
    return builder.Register(registry);
  } catch (const std::invalid_argument& e) {
    throw Error(ErrorCode::kInvalidArgument, "metric '" + name + "': " + e.what());
  }
}

std::vector<double> geometric(double first, double factor, int count) {
  std::vector<double> buckets;
  double value = first;
  for (int i = 0; i < count; ++i, value *= factor) buckets.push_back(value);
  return buckets;
}

}  // namespace

Metrics::Metrics() : registry_(std::make_shared<prometheus::Registry>()) {}

prometheus::Family<prometheus::Counter>& Metrics::counter_family(const std::string& name, const std::string& help) {
  require_metric_name(name, Kind::kCounter);
  return register_family(prometheus::BuildCounter().Name(name).Help(help), *registry_, name);
}

prometheus::Family<prometheus::Gauge>& Metrics::gauge_family(const std::string& name, const std::string& help) {
  require_metric_name(name, Kind::kGauge);
  return register_family(prometheus::BuildGauge().Name(name).Help(help), *registry_, name);
}

prometheus::Family<prometheus::Histogram>& Metrics::histogram_family(const std::string& name,
                                                                     const std::string& help) {
  require_metric_name(name, Kind::kHistogram);
  return register_family(prometheus::BuildHistogram().Name(name).Help(help), *registry_, name);
}

prometheus::Counter& Metrics::counter(const std::string& name, const std::string& help, const Labels& labels) {
  require_labels(labels);
  return counter_family(name, help).Add(labels);
}

prometheus::Gauge& Metrics::gauge(const std::string& name, const std::string& help, const Labels& labels) {
  require_labels(labels);
  return gauge_family(name, help).Add(labels);
}

prometheus::Histogram& Metrics::histogram(const std::string& name, const std::string& help,
                                          const std::vector<double>& buckets, const Labels& labels) {
  require_labels(labels);
  return histogram_family(name, help).Add(labels, buckets);
}

std::vector<double> Metrics::latency_buckets() { return geometric(50e-6, 2, 20); }
std::vector<double> Metrics::size_buckets() { return geometric(64, 4, 11); }
std::vector<double> Metrics::count_buckets() { return geometric(1, 2, 17); }

MetricsExposer::MetricsExposer(const std::string& listen, const std::shared_ptr<prometheus::Registry>& registry,
                               bool announce) {
  const HostPort hp = parse_host_port(listen);
  try {
    exposer_ = std::make_unique<prometheus::Exposer>(format_host_port(hp.host, hp.port), 2);
  } catch (const std::exception& e) {
    throw Error(ErrorCode::kUnavailable, "cannot serve metrics on " + listen + ": " + e.what());
  }
  exposer_->RegisterCollectable(registry);
  const std::vector<int> ports = exposer_->GetListeningPorts();
  if (ports.empty() || ports.front() <= 0) throw Error(ErrorCode::kUnavailable, "metrics endpoint bound no port");
  port_ = ports.front();
  address_ = format_host_port(hp.host, port_);
  if (announce) std::cout << "metrics on " << address_ << std::endl;
  spdlog::info("metrics on http://{}/metrics", address_);
}

MetricsExposer::~MetricsExposer() = default;

}  // namespace slamcast::rpc
