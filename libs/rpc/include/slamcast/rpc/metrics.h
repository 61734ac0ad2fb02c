#pragma once
// Prometheus metrics of a slamcast process: a registry whose builders enforce the naming rules,
// and the HTTP endpoint that serves it at /metrics.
//
// Naming rules (checked; a violation throws Error(kInvalidArgument) at registration):
//  * names match slamcast_[a-z0-9_]+ and use base units;
//  * counters end in _total; gauges and histograms do not;
//  * histograms end in their unit: _seconds, _bytes, or a count unit (_blocks, _frames,
//    _messages); sizes and latencies are histograms, not averages;
//  * no per-session or per-client labels (session, session_id, client, peer, token, user):
//    label values must come from small fixed sets (service, method, direction, code, ...).

#include <map>
#include <memory>
#include <string>
#include <vector>

#include <prometheus/counter.h>
#include <prometheus/exposer.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

namespace slamcast::rpc {

using Labels = std::map<std::string, std::string>;

class Metrics {
 public:
  Metrics();

  const std::shared_ptr<prometheus::Registry>& registry() const { return registry_; }

  // Families; registering the same name again returns the same family.
  prometheus::Family<prometheus::Counter>& counter_family(const std::string& name, const std::string& help);
  prometheus::Family<prometheus::Gauge>& gauge_family(const std::string& name, const std::string& help);
  prometheus::Family<prometheus::Histogram>& histogram_family(const std::string& name, const std::string& help);

  // One series of a family (label names are checked as well).
  prometheus::Counter& counter(const std::string& name, const std::string& help, const Labels& labels = {});
  prometheus::Gauge& gauge(const std::string& name, const std::string& help, const Labels& labels = {});
  prometheus::Histogram& histogram(const std::string& name, const std::string& help,
                                   const std::vector<double>& buckets, const Labels& labels = {});

  // Bucket boundaries: latencies from 50 us to ~26 s, sizes from 64 B to 64 MiB (factor 4),
  // counts from 1 to 65536 (factor 2).
  static std::vector<double> latency_buckets();
  static std::vector<double> size_buckets();
  static std::vector<double> count_buckets();

 private:
  std::shared_ptr<prometheus::Registry> registry_;
};

// Serves a registry on HOST:PORT at /metrics (prometheus-cpp's civetweb server) and prints
// "metrics on HOST:PORT" on stdout (announce) with the bound port. Port 0 picks a free port.
// Throws Error(kInvalidArgument) for a bad address and Error(kUnavailable) when it cannot bind.
class MetricsExposer {
 public:
  MetricsExposer(const std::string& listen, const std::shared_ptr<prometheus::Registry>& registry,
                 bool announce = true);
  ~MetricsExposer();

  int port() const { return port_; }
  const std::string& address() const { return address_; }

 private:
  std::unique_ptr<prometheus::Exposer> exposer_;
  int port_ = 0;
  std::string address_;
};

}  // namespace slamcast::rpc
