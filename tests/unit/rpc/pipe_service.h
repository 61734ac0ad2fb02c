#pragma once
// The slamcast.test.Pipe service used by the rpc tests: real servers, real streams, behaviour
// picked by each chunk's command, and counters that let tests see what the server side did.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <prometheus/counter.h>

#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/test/pipe.grpc.pb.h"

namespace slamcast::test {

struct PipeStats {
  std::atomic<int> started{0};
  std::atomic<int> alive{0};
  std::atomic<int> cancelled{0};
  std::atomic<int> done{0};
  std::atomic<int> full{0};          // sends answered kFull
  std::atomic<int> closed_sends{0};  // sends answered kClosed
  std::atomic<size_t> peak_queued{0};

  void record_peak(size_t queued) {
    size_t seen = peak_queued.load();
    while (queued > seen && !peak_queued.compare_exchange_weak(seen, queued)) {
    }
  }
};

class PipeStream : public rpc::ServerBidiStream<Chunk, Chunk> {
 public:
  PipeStream(grpc::CallbackServerContext* context, rpc::QueueLimits limits, PipeStats* stats)
      : ServerBidiStream(context, limits), stats_(stats) {}
  ~PipeStream() override { --stats_->alive; }

  // Sends one chunk from outside any reaction (producer threads in tests).
  rpc::SendResult push(uint64_t sequence) {
    Chunk chunk;
    chunk.set_sequence(sequence);
    const auto result = send(std::move(chunk));
    if (result == rpc::SendResult::kClosed) ++stats_->closed_sends;
    return result;
  }

 protected:
  void on_message(Chunk& chunk) override {
    switch (chunk.command()) {
      case Chunk::ECHO: {
        // A relay's flow control: when the queue is full, keep the chunk and stop reading
        // until on_writable(), so the client's writes back up instead of piling up here.
        std::lock_guard lock(produce_mutex_);
        if (send(std::move(chunk)) == rpc::SendResult::kFull) {
          ++stats_->full;
          pending_echo_ = std::move(chunk);
          pause_reads();
        }
        break;
      }
      case Chunk::PRODUCE: {
        {
          std::lock_guard lock(produce_mutex_);
          producing_ = true;
          endless_ = chunk.count() == 0;
          count_ = chunk.count();
          size_ = chunk.size();
        }
        produce();
        break;
      }
      case Chunk::FAIL: throw Error(ErrorCode::kInvalidArgument, "chunk rejected");
      default: break;
    }
  }

  void on_writable() override {
    {
      std::lock_guard lock(produce_mutex_);
      if (pending_echo_ && send(std::move(*pending_echo_)) == rpc::SendResult::kQueued) {
        pending_echo_.reset();
        resume_reads();
      }
    }
    produce();
  }
  void on_cancel() override { ++stats_->cancelled; }
  void on_done() override {
    stats_->record_peak(peak_queued());
    ++stats_->done;
  }

 private:
  // Sends until the queue is full; on_writable() resumes. The mutex only orders the two
  // reactions that may produce at once (on_message and on_writable); it is never held long.
  void produce() {
    bool finished = false;
    {
      std::lock_guard lock(produce_mutex_);
      while (producing_ && (endless_ || next_ < count_)) {
        Chunk chunk;
        chunk.set_sequence(next_);
        chunk.set_data(std::string(size_, 'x'));
        const auto result = send(std::move(chunk));
        if (result == rpc::SendResult::kFull) {
          ++stats_->full;
          stats_->record_peak(queued());
          return;
        }
        if (result == rpc::SendResult::kClosed) {
          ++stats_->closed_sends;
          producing_ = false;
          return;
        }
        ++next_;
      }
      finished = producing_;
      producing_ = false;
    }
    if (finished) finish(grpc::Status::OK);
  }

  PipeStats* stats_;
  std::mutex produce_mutex_;
  std::optional<Chunk> pending_echo_;
  bool producing_ = false;
  bool endless_ = false;
  uint64_t next_ = 0;
  uint32_t count_ = 0;
  uint32_t size_ = 0;
};

class PipeService final : public Pipe::CallbackService {
 public:
  explicit PipeService(rpc::QueueLimits limits = {}) : limits_(limits) {}

  // With a secret, Ping checks the caller's token for the scene named in the request's data
  // and role explore, and answers with the token's status.
  void require_tokens(rpc::TokenSecret secret) { secret_.emplace(std::move(secret)); }

  grpc::ServerBidiReactor<Chunk, Chunk>* Stream(grpc::CallbackServerContext* context) override {
    if (streams_counter != nullptr) streams_counter->Increment();
    ++stats.started;
    ++stats.alive;
    auto stream = rpc::start_stream<PipeStream>(context, limits_, &stats);
    streams.add(stream);
    return stream.get();
  }

  grpc::ServerUnaryReactor* Ping(grpc::CallbackServerContext* context, const Chunk* request, Chunk* response) override {
    const rpc::HandlerScope handler;
    auto* reactor = context->DefaultReactor();
    const std::string token = rpc::bearer_token(*context);
    if (secret_) {
      const auto check = rpc::verify_token_for(*secret_, token, request->data(), {rpc::Role::kExplore});
      if (!check.ok()) {
        reactor->Finish(rpc::to_status(check.error));
        return reactor;
      }
    }
    response->set_sequence(request->sequence());
    response->set_data(token);
    reactor->Finish(grpc::Status::OK);
    return reactor;
  }

  PipeStats stats;
  rpc::StreamRegistry<PipeStream> streams;
  prometheus::Counter* streams_counter = nullptr;  // counts opened streams when set

 private:
  rpc::QueueLimits limits_;
  std::optional<rpc::TokenSecret> secret_;
};

// A client stream that records what it receives. Slow mode pauses reads after every message;
// the test resumes them (a reader that lags behind the server).
class PipeClient : public rpc::ClientBidiStream<Chunk, Chunk> {
 public:
  explicit PipeClient(rpc::QueueLimits limits = {}, bool slow = false) : ClientBidiStream(limits), slow_(slow) {}

  void open(Pipe::Stub& stub) {
    start([&stub](grpc::ClientContext* context, grpc::ClientBidiReactor<Chunk, Chunk>* reactor) {
      stub.async()->Stream(context, reactor);
    });
  }

  // Sends, waiting for on_writable() while the queue is full.
  rpc::SendResult send_waiting(Chunk chunk, std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (true) {
      int writable_before;
      {
        std::lock_guard lock(mutex_);
        writable_before = writable_;
      }
      const auto result = send(std::move(chunk));
      if (result != rpc::SendResult::kFull) return result;
      ++full_;
      std::unique_lock lock(mutex_);
      if (!cv_.wait_until(lock, deadline, [&] { return writable_ != writable_before || ended_; })) return result;
      if (ended_) return rpc::SendResult::kClosed;
    }
  }

  bool wait_received(size_t n, std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    std::unique_lock lock(mutex_);
    return cv_.wait_for(lock, timeout, [&] { return sequences_.size() >= n || ended_; }) && sequences_.size() >= n;
  }

  std::vector<uint64_t> sequences() {
    std::lock_guard lock(mutex_);
    return sequences_;
  }
  size_t received() {
    std::lock_guard lock(mutex_);
    return sequences_.size();
  }
  int full_count() const { return full_.load(); }

 protected:
  void on_message(Chunk& chunk) override {
    if (slow_) pause_reads();  // before the test can see the message and resume
    {
      std::lock_guard lock(mutex_);
      sequences_.push_back(chunk.sequence());
    }
    cv_.notify_all();
  }
  void on_writable() override {
    {
      std::lock_guard lock(mutex_);
      ++writable_;
    }
    cv_.notify_all();
  }
  void on_done(const grpc::Status&) override {
    {
      std::lock_guard lock(mutex_);
      ended_ = true;
    }
    cv_.notify_all();
  }

 private:
  const bool slow_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<uint64_t> sequences_;
  int writable_ = 0;
  bool ended_ = false;
  std::atomic<int> full_{0};
};

inline Chunk command(Chunk::Command command, uint32_t count = 0, uint32_t size = 0, uint64_t sequence = 0) {
  Chunk chunk;
  chunk.set_command(command);
  chunk.set_count(count);
  chunk.set_size(size);
  chunk.set_sequence(sequence);
  return chunk;
}

}  // namespace slamcast::test
