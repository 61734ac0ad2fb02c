#include "uplink.h"

#include <spdlog/spdlog.h>

#include "slamcast/rpc/stream.h"

namespace slamcast::reconstruction {

// One attempt: forwards everything to the uplink with its generation, so that late reactions
// of an old call change nothing.
class IngestCall final : public rpc::ClientBidiStream<v1::IngestRequest, v1::IngestResponse> {
 public:
  IngestCall(std::weak_ptr<IngestUplink> uplink, uint64_t generation)
      : ClientBidiStream(rpc::QueueLimits{32, 16 << 20}), uplink_(std::move(uplink)), generation_(generation) {}

 protected:
  void on_message(v1::IngestResponse& response) override {
    if (auto uplink = uplink_.lock()) uplink->on_response(generation_, response);
  }
  void on_writable() override {
    if (auto uplink = uplink_.lock()) uplink->pump(generation_);
  }
  void on_done(const grpc::Status& status) override {
    if (auto uplink = uplink_.lock()) uplink->on_call_done(generation_, status);
  }

 private:
  std::weak_ptr<IngestUplink> uplink_;
  const uint64_t generation_;
};

namespace {

constexpr auto kSourceSettleTime = std::chrono::seconds(3);

// Errors that another attempt cannot fix.
bool permanent(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::ALREADY_EXISTS:
    case grpc::StatusCode::PERMISSION_DENIED:
    case grpc::StatusCode::UNAUTHENTICATED:
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
    case grpc::StatusCode::DATA_LOSS:
    case grpc::StatusCode::UNIMPLEMENTED:
    case grpc::StatusCode::OUT_OF_RANGE:
    case grpc::StatusCode::NOT_FOUND: return true;
    default: return false;
  }
}

}  // namespace

IngestUplink::IngestUplink(Options options, Handlers handlers)
    : options_(std::move(options)), handlers_(std::move(handlers)), stub_(v1::Ingest::NewStub(options_.channel)) {}

IngestUplink::~IngestUplink() { stop(); }

void IngestUplink::start() {
  started_ = std::chrono::steady_clock::now();
  thread_ = std::thread([self = shared_from_this()] { self->connection_loop(); });
}

void IngestUplink::stop() {
  std::shared_ptr<IngestCall> call;
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    call = call_;
  }
  changed_.notify_all();
  if (call) call->cancel();
  // Several threads may stop the uplink at once (the session's and the server's): one joins,
  // the others wait for it.
  std::lock_guard join(join_mutex_);
  if (thread_.joinable()) {
    if (thread_.get_id() == std::this_thread::get_id()) {
      thread_.detach();
    } else {
      thread_.join();
    }
  }
}

uint64_t IngestUplink::enqueue(v1::IngestRequest&& request, uint64_t payload_bytes) {
  uint64_t sequence = 0;
  uint64_t generation = 0;
  {
    std::lock_guard lock(mutex_);
    sequence = next_sequence_++;
    switch (request.message_case()) {
      case v1::IngestRequest::kBlocks: request.mutable_blocks()->set_sequence(sequence); break;
      case v1::IngestRequest::kRemoval: request.mutable_removal()->set_sequence(sequence); break;
      case v1::IngestRequest::kClear: request.mutable_clear()->set_sequence(sequence); break;
      default:
        request.mutable_end()->set_sequence(sequence);
        end_sequence_ = sequence;
        break;
    }
    const uint64_t bytes = std::max<uint64_t>(payload_bytes, request.ByteSizeLong());
    unacked_.push_back(Pending{sequence, std::move(request), bytes});
    unacked_bytes_ += bytes;
    generation = generation_;
  }
  pump(generation);
  return sequence;
}

uint64_t IngestUplink::send_blocks(v1::BlockBatch batch) {
  v1::IngestRequest request;
  const uint64_t bytes = batch.payload().size();
  *request.mutable_blocks()->mutable_batch() = std::move(batch);
  return enqueue(std::move(request), bytes);
}

uint64_t IngestUplink::send_removal(uint64_t reset_id, const std::vector<BlockKey>& keys) {
  v1::IngestRequest request;
  auto* removal = request.mutable_removal();
  removal->set_reset_id(reset_id);
  removal->mutable_keys()->Reserve(static_cast<int>(keys.size()));
  for (BlockKey key : keys) removal->add_keys(key.packed());
  return enqueue(std::move(request), 0);
}

uint64_t IngestUplink::send_end() {
  v1::IngestRequest request;
  request.mutable_end();
  return enqueue(std::move(request), 0);
}

uint64_t IngestUplink::send_clear() {
  v1::IngestRequest request;
  request.mutable_clear();
  return enqueue(std::move(request), 0);
}

void IngestUplink::send_unsequenced(v1::IngestRequest&& request) {
  std::shared_ptr<IngestCall> call;
  {
    std::lock_guard lock(mutex_);
    if (request.has_camera()) latest_camera_ = request.camera();
    if (!ready_ || call_done_ || !call_ || leaving_) return;
    call = call_;
  }
  const uint64_t bytes = request.ByteSizeLong();
  if (call->send(std::move(request)) == rpc::SendResult::kQueued && handlers_.sent_bytes) handlers_.sent_bytes(bytes);
}

void IngestUplink::send_camera(const v1::CameraUpdate& camera) {
  v1::IngestRequest request;
  *request.mutable_camera() = camera;
  send_unsequenced(std::move(request));
}

void IngestUplink::send_texture(const v1::TextureImage& image) {
  v1::IngestRequest request;
  *request.mutable_texture() = image;
  send_unsequenced(std::move(request));
}

void IngestUplink::pump(uint64_t generation) {
  std::unique_lock lock(mutex_);
  if (pumping_) {
    pump_again_ = true;
    return;
  }
  pumping_ = true;
  while (true) {
    pump_again_ = false;
    if (generation != generation_ || !ready_ || call_done_ || stopping_ || leaving_ || !call_ || unacked_.empty()) break;
    const uint64_t front = unacked_.front().sequence;
    if (next_send_ < front) next_send_ = front;
    if (next_send_ - front >= unacked_.size()) break;
    const Pending& pending = unacked_[next_send_ - front];
    v1::IngestRequest copy = pending.request;
    const uint64_t bytes = pending.bytes;
    std::shared_ptr<IngestCall> call = call_;
    // A send may run reactions of this call on this thread: never hold the lock across it.
    lock.unlock();
    const rpc::SendResult result = call->send(std::move(copy));
    lock.lock();
    if (result == rpc::SendResult::kQueued) {
      ++next_send_;
      if (handlers_.sent_bytes) {
        lock.unlock();
        handlers_.sent_bytes(bytes);
        lock.lock();
      }
      continue;
    }
    // kFull: on_writable pumps again (perhaps already did, while we were sending); kClosed:
    // the call is over and the next one resends.
    if (result == rpc::SendResult::kFull && pump_again_) continue;
    break;
  }
  pumping_ = false;
}

void IngestUplink::on_response(uint64_t generation, v1::IngestResponse& response) {
  switch (response.message_case()) {
    case v1::IngestResponse::kWelcome: {
      {
        std::lock_guard lock(mutex_);
        if (generation != generation_) return;
        const uint64_t last = response.welcome().last_durable_sequence();
        if (last < durable_) {
          fail_locked(grpc::Status(grpc::StatusCode::DATA_LOSS,
                                   "the model server lost acknowledged blocks: it has sequence " +
                                       std::to_string(last) + ", it acknowledged " + std::to_string(durable_)));
          return;
        }
        while (!unacked_.empty() && unacked_.front().sequence <= last) {
          unacked_bytes_ -= unacked_.front().bytes;
          unacked_.pop_front();
        }
        durable_ = std::max(durable_, last);
        if (end_sequence_ != 0 && durable_ >= end_sequence_) end_acknowledged_ = true;
        ready_ = true;
        ever_welcomed_ = true;
        welcomed_generation_ = generation;
        next_send_ = last + 1;
      }
      changed_.notify_all();
      if (handlers_.acknowledged) handlers_.acknowledged(response.welcome().last_durable_sequence());
      pump(generation);
      std::optional<v1::CameraUpdate> camera;
      {
        std::lock_guard lock(mutex_);
        camera = latest_camera_;
      }
      if (camera) send_camera(*camera);
      return;
    }
    case v1::IngestResponse::kAck: {
      const uint64_t ack = response.ack().durable_sequence();
      {
        std::lock_guard lock(mutex_);
        if (generation != generation_ || ack <= durable_) return;
        durable_ = ack;
        while (!unacked_.empty() && unacked_.front().sequence <= ack) {
          unacked_bytes_ -= unacked_.front().bytes;
          unacked_.pop_front();
        }
        if (end_sequence_ != 0 && durable_ >= end_sequence_) end_acknowledged_ = true;
      }
      changed_.notify_all();
      if (handlers_.acknowledged) handlers_.acknowledged(ack);
      return;
    }
    case v1::IngestResponse::kTextureRequest:
      if (handlers_.texture_request) handlers_.texture_request(response.texture_request());
      return;
    case v1::IngestResponse::kResetRequest:
      if (handlers_.reset_request) handlers_.reset_request(response.reset_request());
      return;
    case v1::IngestResponse::kError:
      spdlog::warn("model server, scene {}: {} (code {})", options_.hello.scene_id(), response.error().message(),
                   response.error().code());
      return;
    default: return;
  }
}

void IngestUplink::on_call_done(uint64_t generation, const grpc::Status& status) {
  {
    std::lock_guard lock(mutex_);
    if (generation != generation_) return;
    call_done_ = true;
    ready_ = false;
    // The scene's previous source may still be closing its call: ALREADY_EXISTS is retried for
    // a short while before it counts.
    const bool settling = status.error_code() == grpc::StatusCode::ALREADY_EXISTS &&
                          std::chrono::steady_clock::now() - started_ < kSourceSettleTime;
    if (!stopping_ && !leaving_ && permanent(status.error_code()) && !settling && !end_acknowledged_) fail_locked(status);
  }
  changed_.notify_all();
}

void IngestUplink::fail_locked(const grpc::Status& status) {
  if (failure_) return;
  failure_ = status;
  stopping_ = true;  // the connection loop cancels the call and reports the failure
  spdlog::error("scene {}: the model server refused the stream: {} (code {})", options_.hello.scene_id(),
                status.error_message(), static_cast<int>(status.error_code()));
}

void IngestUplink::connection_loop() {
  rpc::Backoff backoff(options_.backoff);
  std::unique_lock lock(mutex_);
  while (!stopping_) {
    auto call = std::make_shared<IngestCall>(weak_from_this(), ++generation_);
    call_ = call;
    call_done_ = false;
    ready_ = false;
    const uint64_t generation = generation_;
    const bool reconnect = generation > 1;
    lock.unlock();
    if (reconnect && handlers_.reconnected) handlers_.reconnected();
    v1::IngestRequest hello;
    *hello.mutable_hello() = options_.hello;
    call->send(std::move(hello));
    call->start([this](grpc::ClientContext* context, grpc::ClientBidiReactor<v1::IngestRequest, v1::IngestResponse>* r) {
      context->set_wait_for_ready(false);
      stub_->async()->Stream(context, r);
    });
    lock.lock();
    changed_.wait(lock, [&] { return call_done_ || stopping_ || (end_acknowledged_ && ready_); });
    if (end_acknowledged_ && !call_done_ && !stopping_) {
      // Everything is durable: half-close, the server ends the call with OK.
      lock.unlock();
      call->writes_done();
      lock.lock();
      changed_.wait(lock, [&] { return call_done_ || stopping_; });
      break;
    }
    if (stopping_ || leaving_) break;
    if (end_acknowledged_) break;
    // A call that was welcomed worked: start the backoff from the beginning.
    if (ever_welcomed_ && welcomed_generation_ == generation) backoff.reset();
    const auto delay = backoff.next();
    changed_.wait_for(lock, delay, [&] { return stopping_ || leaving_; });
    if (leaving_) break;
  }
  std::shared_ptr<IngestCall> call = call_;
  const std::optional<grpc::Status> failure = failure_;
  lock.unlock();
  changed_.notify_all();
  if (call) {
    call->cancel();
    call->wait();
    // gRPC runs OnDone on its own thread: wait until the reactor is gone, so that nothing of
    // the call outlives the uplink (or the process).
    std::weak_ptr<IngestCall> gone = call;
    call.reset();
    {
      std::lock_guard reset(mutex_);
      call_.reset();
      ready_ = false;
    }
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
    while (!gone.expired() && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  }
  {
    std::lock_guard done(mutex_);
    loop_over_ = true;
  }
  changed_.notify_all();
  if (failure && handlers_.failed) handlers_.failed(*failure);
}

void IngestUplink::leave(const std::string& new_owner, std::chrono::milliseconds timeout) {
  std::shared_ptr<IngestCall> call;
  {
    std::lock_guard lock(mutex_);
    leaving_ = true;
    if (ready_ && !call_done_ && !stopping_) call = call_;
  }
  changed_.notify_all();
  if (call) {
    v1::IngestRequest notice;
    notice.mutable_moved()->set_new_owner(new_owner);
    // Behind the packages still queued on the call; wait for room rather than drop it.
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    rpc::SendResult result = call->send(v1::IngestRequest(notice));
    while (result == rpc::SendResult::kFull && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      result = call->send(v1::IngestRequest(notice));
    }
    if (result == rpc::SendResult::kQueued) {
      call->writes_done();
      std::unique_lock lock(mutex_);
      changed_.wait_until(lock, deadline, [&] { return call_done_ || stopping_; });
    }
  }
  stop();
}

bool IngestUplink::wait_closed(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  return changed_.wait_for(lock, timeout, [&] { return loop_over_; });
}

bool IngestUplink::has_room() const {
  std::lock_guard lock(mutex_);
  return unacked_bytes_ < options_.max_unacked_bytes;
}

bool IngestUplink::wait_for_room(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  return changed_.wait_for(lock, timeout, [&] { return unacked_bytes_ < options_.max_unacked_bytes || stopping_; }) &&
         !stopping_;
}

IngestUplink::WelcomeWait IngestUplink::wait_welcome(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  changed_.wait_for(lock, timeout, [&] { return ever_welcomed_ || failure_.has_value() || stopping_; });
  if (failure_) return WelcomeWait::kFailed;
  return ever_welcomed_ ? WelcomeWait::kWelcomed : WelcomeWait::kTimedOut;
}

bool IngestUplink::wait_durable(uint64_t sequence, std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  changed_.wait_for(lock, timeout, [&] { return durable_ >= sequence || stopping_; });
  return durable_ >= sequence;
}

uint64_t IngestUplink::durable() const {
  std::lock_guard lock(mutex_);
  return durable_;
}

uint64_t IngestUplink::unacked_bytes() const {
  std::lock_guard lock(mutex_);
  return unacked_bytes_;
}

bool IngestUplink::connected() const {
  std::lock_guard lock(mutex_);
  return ready_ && !call_done_;
}

std::optional<grpc::Status> IngestUplink::failure() const {
  std::lock_guard lock(mutex_);
  return failure_;
}

}  // namespace slamcast::reconstruction
