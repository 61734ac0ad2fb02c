#include "slamcast/explore_bench/bench_client.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <thread>

#include "slamcast/core/error.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/explore.grpc.pb.h"

namespace slamcast::explore_bench {

using Clock = std::chrono::steady_clock;

double BenchResult::latency(double q) const {
  if (latencies.empty()) return 0;
  std::vector<double> sorted = latencies;
  const size_t index = std::min(sorted.size() - 1, static_cast<size_t>(std::ceil(q * sorted.size())) - (q > 0 ? 1 : 0));
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<ptrdiff_t>(index), sorted.end());
  return sorted[index];
}

namespace {

// One viewer: requests on demand, counts what comes back, keeps nothing.
class BenchCall final : public rpc::ClientBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  BenchCall() : ClientBidiStream(rpc::QueueLimits{64, 0}) {}

  struct Counts {
    uint64_t requests = 0, answered = 0, errors = 0, missed = 0, blocks = 0, removals = 0, bytes = 0, empty = 0;
    std::vector<double> latencies;
  };

  void open(const std::shared_ptr<grpc::Channel>& channel, const BenchOptions& options) {
    v1::ExploreRequest hello;
    hello.mutable_hello()->set_scene_id(options.scene);
    hello.mutable_hello()->set_client_name("slamcast bench");
    hello.mutable_hello()->set_preferred_codec(options.codec);
    send(std::move(hello));
    stub_ = v1::Explore::NewStub(channel);
    start([this](grpc::ClientContext* context, grpc::ClientBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* r) {
      stub_->async()->Stream(context, r);
    });
  }

  // Waits for the welcome; false when the call ended first or the time ran out.
  bool welcomed(Clock::time_point deadline) {
    std::unique_lock lock(mutex_);
    return cv_.wait_until(lock, deadline, [&] { return welcomed_ || ended_; }) && welcomed_;
  }

  // One tick: a request unless max_in_flight answers are outstanding.
  void tick(const BenchOptions& options, bool counted) {
    v1::ExploreRequest request;
    {
      std::lock_guard lock(mutex_);
      if (ended_) return;
      if (sent_.size() >= options.max_in_flight) {
        if (counted) ++counts_.missed;
        return;
      }
      const uint64_t id = next_id_++;
      auto* r = request.mutable_block_request();
      r->set_request_id(id);
      r->set_max_blocks(options.max_blocks);
      r->set_strategy(options.strategy);
      r->set_acknowledged_batch(acknowledged_);
      sent_.emplace(id, Sent{Clock::now(), counted});
      if (counted) ++counts_.requests;
    }
    if (send(std::move(request)) != rpc::SendResult::kQueued) {
      std::lock_guard lock(mutex_);
      sent_.erase(next_id_ - 1);
    }
  }

  bool synced() {
    std::lock_guard lock(mutex_);
    return synced_;
  }
  bool idle() {
    std::lock_guard lock(mutex_);
    return sent_.empty() || ended_;
  }
  Counts take_counts() {
    std::lock_guard lock(mutex_);
    Counts out = std::move(counts_);
    counts_ = Counts{};
    synced_ = false;
    return out;
  }

 protected:
  void on_message(v1::ExploreResponse& response) override {
    const auto now = Clock::now();
    std::lock_guard lock(mutex_);
    switch (response.message_case()) {
      case v1::ExploreResponse::kWelcome:
        welcomed_ = true;
        cv_.notify_all();
        break;
      case v1::ExploreResponse::kBlocks: {
        const auto& batch = response.blocks();
        const auto it = sent_.find(batch.request_id());
        if (it == sent_.end()) break;
        if (batch.batch_sequence() != 0) acknowledged_ = batch.batch_sequence();
        if (batch.pending_blocks() == 0) synced_ = true;
        if (it->second.counted) {
          ++counts_.answered;
          counts_.blocks += batch.blocks().block_count();
          counts_.removals += static_cast<uint64_t>(batch.removed_keys_size());
          counts_.bytes += response.ByteSizeLong();
          if (batch.blocks().block_count() == 0 && batch.removed_keys_size() == 0) ++counts_.empty;
          counts_.latencies.push_back(std::chrono::duration<double>(now - it->second.at).count());
        }
        sent_.erase(it);
        break;
      }
      case v1::ExploreResponse::kError: {
        const auto it = sent_.find(response.error().request_id());
        if (it != sent_.end()) {
          if (it->second.counted) ++counts_.errors;
          sent_.erase(it);
        }
        break;
      }
      default: break;  // peers, textures: not part of the benchmark
    }
  }
  void on_done(const grpc::Status& status) override {
    {
      std::lock_guard lock(mutex_);
      ended_ = true;
      if (!status.ok() && welcomed_) ++counts_.errors;
    }
    cv_.notify_all();
  }

 private:
  struct Sent {
    Clock::time_point at;
    bool counted;
  };

  std::unique_ptr<v1::Explore::Stub> stub_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool welcomed_ = false;
  bool ended_ = false;
  bool synced_ = false;
  uint64_t next_id_ = 1;
  uint64_t acknowledged_ = 0;
  std::map<uint64_t, Sent> sent_;
  Counts counts_;
};

}  // namespace

struct BenchViewers::Impl {
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  std::vector<std::shared_ptr<BenchCall>> calls;
};

BenchViewers::BenchViewers(const BenchOptions& options) : impl_(std::make_unique<Impl>()) {
  rpc::ChannelOptions channel = options.channel;
  channel.own_connection = options.own_connections;
  for (size_t i = 0; i < options.viewers; ++i) {
    if (impl_->channels.empty() || options.own_connections) impl_->channels.push_back(rpc::make_channel(channel));
    auto call = std::make_shared<BenchCall>();
    call->open(impl_->channels.back(), options);
    impl_->calls.push_back(std::move(call));
  }
  const auto deadline = Clock::now() + std::chrono::seconds(30);
  std::vector<std::shared_ptr<BenchCall>> welcomed;
  for (auto& call : impl_->calls) {
    if (call->welcomed(deadline)) {
      welcomed.push_back(call);
    } else {
      call->cancel();
    }
  }
  impl_->calls.swap(welcomed);
  if (impl_->calls.empty()) throw Error(ErrorCode::kUnavailable, "no viewer could join scene '" + options.scene + "'");
}

BenchViewers::~BenchViewers() {
  for (auto& call : impl_->calls) call->writes_done();
  for (auto& call : impl_->calls) {
    if (!call->wait_for(std::chrono::seconds(5))) {
      call->cancel();
      call->wait();
    }
  }
}

size_t BenchViewers::connected() const { return impl_->calls.size(); }

BenchResult BenchViewers::run(const BenchOptions& options) {
  require(options.rate_hz > 0 && options.max_blocks > 0 && options.max_in_flight > 0, ErrorCode::kInvalidArgument,
          "bench: rate, request size and in-flight limit must be positive");
  auto& calls = impl_->calls;
  const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / options.rate_hz));
  const auto begin = Clock::now();
  const auto measured_from = begin + options.warmup;
  const auto end = measured_from + options.duration;
  for (auto& call : calls) call->take_counts();
  // Viewers spread evenly over one period, so the server sees a steady stream, not bursts.
  std::vector<Clock::time_point> due(calls.size());
  for (size_t i = 0; i < calls.size(); ++i) due[i] = begin + period * i / calls.size();
  while (true) {
    const auto now = Clock::now();
    if (now >= end) break;
    if (options.until_synced && now >= measured_from &&
        std::all_of(calls.begin(), calls.end(), [](const auto& c) { return c->synced(); })) {
      break;
    }
    Clock::time_point next = end;
    for (size_t i = 0; i < calls.size(); ++i) {
      if (due[i] <= now) {
        calls[i]->tick(options, now >= measured_from);
        due[i] += period;
        // Fallen behind by more than a period (the client thread was starved): skip ahead.
        if (due[i] < now) due[i] = now + period;
      }
      next = std::min(next, due[i]);
    }
    std::this_thread::sleep_until(std::min(next, end));
  }
  const auto stop = Clock::now();
  // Let outstanding answers arrive so that slow ones count.
  const auto grace = stop + std::chrono::seconds(5);
  while (Clock::now() < grace && !std::all_of(calls.begin(), calls.end(), [](const auto& c) { return c->idle(); })) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }

  BenchResult result;
  result.viewers = calls.size();
  result.seconds = std::chrono::duration<double>(stop - std::max(measured_from, begin)).count();
  result.synced = true;
  for (auto& call : calls) {
    result.synced = result.synced && call->synced();
    BenchCall::Counts c = call->take_counts();
    result.requests += c.requests;
    result.answered += c.answered;
    result.errors += c.errors;
    result.missed_ticks += c.missed;
    result.blocks += c.blocks;
    result.removals += c.removals;
    result.bytes += c.bytes;
    result.empty_batches += c.empty;
    result.latencies.insert(result.latencies.end(), c.latencies.begin(), c.latencies.end());
  }
  return result;
}

BenchResult run_bench(const BenchOptions& options) {
  BenchViewers viewers(options);
  return viewers.run(options);
}

}  // namespace slamcast::explore_bench
