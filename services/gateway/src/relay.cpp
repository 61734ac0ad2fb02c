#include "relay.h"

#include <chrono>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/status.h"

namespace slamcast::gateway {

using rpc::SendResult;

// ---------------------------------------------------------------------------------------------
// LiveCalls

LiveCalls::Token::Token(std::shared_ptr<LiveCalls> owner) : owner_(std::move(owner)) {
  std::lock_guard lock(owner_->mutex_);
  ++owner_->count_;
}

LiveCalls::Token::~Token() {
  std::lock_guard lock(owner_->mutex_);
  if (--owner_->count_ == 0) owner_->idle_.notify_all();
}

size_t LiveCalls::count() const {
  std::lock_guard lock(mutex_);
  return count_;
}

bool LiveCalls::wait_idle(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  return idle_.wait_for(lock, timeout, [&] { return count_ == 0; });
}

// ---------------------------------------------------------------------------------------------
// BackendCall

void BackendCall::open(const std::string& method) {
  start([&](grpc::ClientContext* context, grpc::ClientBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* reactor) {
    stub_.PrepareBidiStreamingCall(context, method, grpc::StubOptions(), reactor);
  });
}

void BackendCall::abandon() {
  abandoned_.store(true);
  cancel();
}

void BackendCall::on_message(grpc::ByteBuffer& message) {
  if (auto relay = relay_.lock()) {
    relay->forward_down(message, *this);
  } else {
    abandon();
  }
}

void BackendCall::on_writable() {
  if (auto relay = relay_.lock()) relay->backend_writable();
}

void BackendCall::on_done(const grpc::Status& status) {
  if (auto relay = relay_.lock()) relay->backend_done(status, abandoned());
}

// ---------------------------------------------------------------------------------------------
// RelayStream

RelayStream::RelayStream(grpc::CallbackServerContext* context, const RelayedService* service,
                         const RelaySettings* settings, std::string method)
    : ServerBidiStream(context, settings->queue),
      service_(service),
      settings_(settings),
      method_(std::move(method)),
      token_(rpc::bearer_token(*context)),
      token_check_(rpc::verify_token(*settings->secret, token_)),
      bucket_(settings->max_requests_per_second) {
  service_->active_streams->Increment();
}

RelayStream::~RelayStream() = default;

void RelayStream::check_token() {
  if (token_check_.ok()) return;
  settings_->auth_failures[static_cast<int>(token_check_.error)]->Increment();
  spdlog::debug("{} stream from {}: {}", service_->label, context()->peer(), rpc::to_string(token_check_.error));
  finish(rpc::to_status(token_check_.error));
}

void RelayStream::end(const grpc::Status& status) {
  finish(status);
  drop_backend();
}

std::shared_ptr<BackendCall> RelayStream::backend() const {
  std::lock_guard lock(mutex_);
  return backend_;
}

void RelayStream::drop_backend() {
  if (auto call = backend()) call->abandon();
}

void RelayStream::on_message(grpc::ByteBuffer& message) {
  if (!token_check_.ok()) {
    finish(rpc::to_status(token_check_.error));  // check_token() may not have run yet
    return;
  }
  if (!backend()) {
    open_backend(message);
    return;
  }
  if (!bucket_.take()) {
    end(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                     fmt::format("more than {} messages per second on this stream", bucket_.rate())));
    return;
  }
  forward_up(message);
}

void RelayStream::open_backend(grpc::ByteBuffer& hello) {
  const std::string scene = service_->scene_of_hello(hello);  // Error(kInvalidArgument) ends the call
  if (const auto error = rpc::authorize(*token_check_.claims, scene, {service_->role})) {
    settings_->auth_failures[static_cast<int>(*error)]->Increment();
    finish(rpc::to_status(*error));
    return;
  }
  std::string address;
  try {
    address = service_->backends->owner(scene);
  } catch (const Error&) {
    service_->backend_errors->Increment();
    throw;
  }
  auto self = std::static_pointer_cast<RelayStream>(shared_from_this());
  auto call = std::make_shared<BackendCall>(*settings_, self, service_->backends->channel(address));
  grpc::ClientContext& backend_context = call->context();
  if (!token_.empty()) backend_context.AddMetadata("authorization", "Bearer " + token_);
  if (context()->deadline() != std::chrono::system_clock::time_point::max()) {
    backend_context.set_deadline(context()->deadline());
  }
  const size_t bytes = hello.Length();
  call->send(std::move(hello));  // the first message always fits the empty queue
  service_->upstream_bytes->Increment(static_cast<double>(bytes));
  bool client_gone = false;
  {
    std::lock_guard lock(mutex_);
    backend_ = call;
    client_gone = client_gone_;
  }
  call->open(method_);
  if (client_gone || closed()) call->abandon();
  spdlog::debug("{} for scene {} -> {}", method_, scene, address);
}

void RelayStream::forward_up(grpc::ByteBuffer& message) {
  const auto call = backend();
  std::lock_guard lock(up_mutex_);
  const size_t bytes = message.Length();
  switch (call->send(std::move(message))) {
    case SendResult::kQueued: service_->upstream_bytes->Increment(static_cast<double>(bytes)); break;
    case SendResult::kFull:
      pending_up_ = std::move(message);
      pause_reads();
      break;
    case SendResult::kClosed: break;  // the backend call is ending; its status ends this call
  }
}

void RelayStream::backend_writable() {
  {
    std::lock_guard lock(up_mutex_);
    if (!pending_up_) return;
    const size_t bytes = pending_up_->Length();
    const SendResult result = backend()->send(std::move(*pending_up_));
    if (result == SendResult::kFull) return;  // a later on_writable() comes
    if (result == SendResult::kQueued) service_->upstream_bytes->Increment(static_cast<double>(bytes));
    pending_up_.reset();
  }
  resume_reads();
}

void RelayStream::forward_down(grpc::ByteBuffer& message, BackendCall& call) {
  std::lock_guard lock(down_mutex_);
  const size_t bytes = message.Length();
  switch (send(std::move(message))) {
    case SendResult::kQueued: service_->downstream_bytes->Increment(static_cast<double>(bytes)); break;
    case SendResult::kFull:
      pending_down_ = std::move(message);
      call.pause_reads();
      break;
    case SendResult::kClosed: call.abandon(); break;  // the client's call is over
  }
}

void RelayStream::on_writable() {
  {
    std::lock_guard lock(down_mutex_);
    if (!pending_down_) return;
    const size_t bytes = pending_down_->Length();
    const SendResult result = send(std::move(*pending_down_));
    if (result == SendResult::kFull) return;
    if (result == SendResult::kQueued) service_->downstream_bytes->Increment(static_cast<double>(bytes));
    pending_down_.reset();
  }
  if (auto call = backend()) call->resume_reads();
}

void RelayStream::backend_done(const grpc::Status& status, bool abandoned) {
  bool client_gone = false;
  {
    std::lock_guard lock(mutex_);
    client_gone = client_gone_;
  }
  if (!status.ok() && !abandoned && !client_gone) {
    service_->backend_errors->Increment();
    spdlog::debug("{} backend ended the stream: {} {}", service_->label, static_cast<int>(status.error_code()),
                  status.error_message());
  }
  finish(status);
}

void RelayStream::on_reads_done() {
  // A cancelled call ends its reads too: that must reach the backend as a cancel, not as a
  // half-close.
  if (context()->IsCancelled()) {
    drop_backend();
    return;
  }
  const auto call = backend();
  if (!call) {
    finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "the stream ended before its hello"));
    return;
  }
  call->writes_done();  // the backend's status ends this call
}

void RelayStream::on_cancel() {
  {
    std::lock_guard lock(mutex_);
    client_gone_ = true;
  }
  drop_backend();
}

void RelayStream::on_done() {
  service_->active_streams->Decrement();
  drop_backend();
}

}  // namespace slamcast::gateway
