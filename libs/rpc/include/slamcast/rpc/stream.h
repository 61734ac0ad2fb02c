#pragma once
// Bidirectional streams on gRPC's callback (reactor) API, server and client side, with the
// house rules built in: one write in flight per stream, a bounded outbound queue, and reactions
// that never block.
//
// send() may be called from any thread. It queues the message and returns kQueued, or kFull
// when the queue holds its limit (the message is then left untouched with the caller, who may
// drop it, retry after on_writable(), or finish the stream), or kClosed once the stream is
// finishing or over. on_writable() runs when the queue has drained to half its limit after a
// kFull: producers resume there instead of waiting.
//
// Reads: one read in flight; every message goes to on_message() on a gRPC thread, which must
// not block (hand heavy work to a pool). pause_reads()/resume_reads() stop and restart reading
// (flow control: the peer's writes back up through HTTP/2 until reads resume); a client whose
// reads are paused notices that the call ended only when it resumes (or cancels). An exception
// thrown by on_message() (or any other hook) ends the stream with its status (rpc/status.h:
// slamcast::Error keeps its code, anything else is INTERNAL).
//
// Lifetime: streams are created by start_stream() (server) or std::make_shared (client) and
// keep themselves alive until gRPC's OnDone; any shared_ptr taken meanwhile (e.g. by a
// producer thread) stays valid after it, and send() then returns kClosed.
//
// Server:
//   class Echo : public slamcast::rpc::ServerBidiStream<Msg, Msg> {
//    public:
//     using ServerBidiStream::ServerBidiStream;
//     void on_message(Msg& m) override { if (send(std::move(m)) != SendResult::kQueued) finish(...); }
//   };
//   grpc::ServerBidiReactor<Msg, Msg>* Stream(grpc::CallbackServerContext* ctx) override {
//     return slamcast::rpc::start_stream<Echo>(ctx).get();
//   }
// Client:
//   auto call = std::make_shared<MyClient>();
//   call->start([&](grpc::ClientContext* ctx, auto* reactor) { stub->async()->Stream(ctx, reactor); });
//   call->send(std::move(hello)); ... call->writes_done(); grpc::Status status = call->wait();

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <utility>
#include <vector>

#include <google/protobuf/message_lite.h>
#include <grpcpp/client_context.h>
#include <grpcpp/support/byte_buffer.h>
#include <grpcpp/support/client_callback.h>
#include <grpcpp/support/server_callback.h>
#include <grpcpp/support/status.h>

#include "slamcast/rpc/happens_before.h"
#include "slamcast/rpc/status.h"

namespace slamcast::rpc {

enum class SendResult { kQueued, kFull, kClosed };

struct QueueLimits {
  // Messages queued for a stream, the one being written included (>= 1).
  size_t max_messages = 64;
  // Serialized bytes queued, 0 = no byte limit. A message larger than the limit is still
  // accepted into an empty queue, so that it can be sent at all.
  size_t max_bytes = 0;
};

inline size_t wire_size(const google::protobuf::MessageLite& message) { return message.ByteSizeLong(); }
inline size_t wire_size(const grpc::ByteBuffer& buffer) { return buffer.Length(); }

namespace detail {

// The outbound queue's state machine; not thread-safe (the streams hold their mutex around it).
// The front message is the one gRPC is writing while writing() is true; std::deque keeps its
// address stable while others are pushed behind it.
template <class Message>
class OutboundQueue {
 public:
  explicit OutboundQueue(QueueLimits limits) : limits_(limits) {
    if (limits_.max_messages == 0) limits_.max_messages = 1;
  }

  // On kQueued, *write_now is the message to hand to gRPC now, or nullptr when a write is
  // already in flight (it will be written after the ones ahead of it).
  SendResult push(Message& message, const Message** write_now) {
    *write_now = nullptr;
    if (closed_) return SendResult::kClosed;
    const size_t bytes = limits_.max_bytes != 0 ? wire_size(message) : 0;
    const bool over_bytes = limits_.max_bytes != 0 && !entries_.empty() && bytes_ + bytes > limits_.max_bytes;
    if (entries_.size() >= limits_.max_messages || over_bytes) {
      saw_full_ = true;
      return SendResult::kFull;
    }
    entries_.push_back(Entry{std::move(message), bytes});
    bytes_ += bytes;
    if (entries_.size() > peak_) peak_ = entries_.size();
    if (!writing_) {
      writing_ = true;
      *write_now = &entries_.front().message;
    }
    return SendResult::kQueued;
  }

  struct AfterWrite {
    const Message* next = nullptr;  // hand to gRPC now
    bool idle = false;              // nothing in flight any more
    bool writable = false;          // drained to half after a kFull
  };

  // gRPC finished writing the front message; ok = false means the stream broke, and the queue
  // then drops everything and closes.
  AfterWrite write_done(bool ok) {
    AfterWrite after;
    if (!entries_.empty()) {
      bytes_ -= entries_.front().bytes;
      entries_.pop_front();
    }
    if (!ok) {
      closed_ = true;
      entries_.clear();
      bytes_ = 0;
    }
    if (entries_.empty()) {
      writing_ = false;
      after.idle = true;
    } else {
      after.next = &entries_.front().message;
    }
    if (saw_full_ && !closed_ && entries_.size() <= limits_.max_messages / 2 &&
        (limits_.max_bytes == 0 || bytes_ <= limits_.max_bytes / 2)) {
      saw_full_ = false;
      after.writable = true;
    }
    return after;
  }

  // No more pushes; what is queued is still written.
  void close() { closed_ = true; }
  // Closes and drops what gRPC has not started writing.
  void drop_pending() {
    closed_ = true;
    while (entries_.size() > (writing_ ? 1u : 0u)) {
      bytes_ -= entries_.back().bytes;
      entries_.pop_back();
    }
  }

  bool writing() const { return writing_; }
  // The message being written (writing() only).
  const Message* front() const { return &entries_.front().message; }
  bool closed() const { return closed_; }
  size_t size() const { return entries_.size(); }
  size_t bytes() const { return bytes_; }
  size_t peak() const { return peak_; }

 private:
  struct Entry {
    Message message;
    size_t bytes;
  };
  QueueLimits limits_;
  std::deque<Entry> entries_;
  size_t bytes_ = 0;
  size_t peak_ = 0;
  bool writing_ = false;
  bool closed_ = false;
  bool saw_full_ = false;
};

// What gRPC orders between a reactor's operations and its reactions, for ThreadSanitizer
// (happens_before.h): a reaction comes after the start of the call and of the operation it
// reports; OnDone after every other reaction. One key per kind of operation (each kind has at
// most one in flight), so that reactions to different operations stay unordered as they are.
enum class Handoff : unsigned char { kStart, kRead, kWrite, kWritesDone, kDone };

inline const void* handoff_key(const void* reactor, Handoff handoff) {
  return static_cast<const char*>(reactor) + static_cast<unsigned char>(handoff);
}

// Scope of one reaction (not OnDone, which may destroy the reactor).
class Reaction {
 public:
#if defined(SLAMCAST_TSAN)
  Reaction(const void* reactor, Handoff handoff) : reactor_(reactor) {
    SLAMCAST_HAPPENS_AFTER(handoff_key(reactor, Handoff::kStart));
    SLAMCAST_HAPPENS_AFTER(handoff_key(reactor, handoff));
  }
  ~Reaction() { SLAMCAST_HAPPENS_BEFORE(handoff_key(reactor_, Handoff::kDone)); }

 private:
  const OurCode checked_;
  const void* reactor_;
#else
  Reaction(const void*, Handoff) {}
#endif
};

}  // namespace detail

// ---------------------------------------------------------------------------------------------
// Server side.

template <class Request, class Response>
class ServerBidiStream : public grpc::ServerBidiReactor<Request, Response>,
                         public std::enable_shared_from_this<ServerBidiStream<Request, Response>> {
 public:
  using RequestType = Request;
  using ResponseType = Response;

  // Queues a message (see the top of this file). On kFull and kClosed `message` is untouched.
  SendResult send(Response&& message) {
    const Response* write_now = nullptr;
    SendResult result;
    {
      std::lock_guard lock(mutex_);
      if (finish_requested_) return SendResult::kClosed;
      result = queue_.push(message, &write_now);
    }
    if (write_now != nullptr) start_write(write_now);
    return result;
  }

  // Ends the stream with `status` once the queued messages are written. Later sends return
  // kClosed; later finish() calls are ignored.
  void finish(grpc::Status status) {
    bool finish_now = false;
    {
      std::lock_guard lock(mutex_);
      if (finish_requested_) return;
      finish_requested_ = true;
      final_status_ = std::move(status);
      queue_.close();
      finish_now = !queue_.writing() && take_finish_locked();
    }
    if (finish_now) finish_call();
  }

  void pause_reads() {
    std::lock_guard lock(mutex_);
    reads_paused_ = true;
  }

  void resume_reads() {
    {
      std::lock_guard lock(mutex_);
      if (!reads_paused_) return;
      reads_paused_ = false;
      if (reading_ || reads_done_ || finish_requested_) return;
      reading_ = true;
      ++starting_reads_;
    }
    start_read();
    bool finish_now = false;
    {
      // A finish that came in while the read was being started was deferred to here, so that
      // the call cannot complete between the decision to read and StartRead.
      std::lock_guard lock(mutex_);
      --starting_reads_;
      finish_now = finish_deferred_ && starting_reads_ == 0 && !finish_called_;
      if (finish_now) finish_called_ = true;
    }
    if (finish_now) finish_call();
  }

  // Finishing, cancelled or done: sends are refused.
  bool closed() const {
    std::lock_guard lock(mutex_);
    return finish_requested_;
  }
  bool cancelled() const {
    std::lock_guard lock(mutex_);
    return cancelled_;
  }
  // Messages queued now (the one being written included), and the most there ever were.
  size_t queued() const {
    std::lock_guard lock(mutex_);
    return queue_.size();
  }
  size_t peak_queued() const {
    std::lock_guard lock(mutex_);
    return queue_.peak();
  }

  grpc::CallbackServerContext* context() const { return context_; }

 protected:
  explicit ServerBidiStream(grpc::CallbackServerContext* context, QueueLimits limits = {})
      : context_(context), queue_(limits) {}

  // A message from the client (on a gRPC thread; must not block).
  virtual void on_message(Request& message) = 0;
  // The client half-closed. Default: finish with OK once the queue is written.
  virtual void on_reads_done() { finish(grpc::Status::OK); }
  // The queue drained to half its limit after a send() returned kFull.
  virtual void on_writable() {}
  // The client cancelled or the connection broke; the stream finishes by itself.
  virtual void on_cancel() {}
  // The last reaction. Keep it short: gRPC waits for it.
  virtual void on_done() {}

 private:
  template <class Stream, class... Args>
  friend std::shared_ptr<Stream> start_stream(Args&&... args);

  void begin() {
    self_ = this->shared_from_this();
    {
      std::lock_guard lock(mutex_);
      reading_ = true;
    }
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kStart));
    start_read();
  }

  void start_read() {
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kRead));
    const GrpcCode grpc;
    this->StartRead(&request_);
  }
  void start_write(const Response* message) {
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kWrite));
    const GrpcCode grpc;
    this->StartWrite(message);
  }
  void finish_call() {
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kDone));
    const GrpcCode grpc;
    this->Finish(final_status_);
  }

  // Whether this caller is the one to call Finish (exactly once, never while a read is being
  // started outside a reaction).
  bool take_finish_locked() {
    if (finish_called_) return false;
    if (starting_reads_ > 0) {
      finish_deferred_ = true;
      return false;
    }
    finish_called_ = true;
    return true;
  }

  template <class Hook>
  void guarded(Hook&& hook) {
    try {
      hook();
    } catch (...) {
      finish(to_status(std::current_exception()));
    }
  }

  void OnReadDone(bool ok) final {
    const detail::Reaction reaction(this, detail::Handoff::kRead);
    if (!ok) {
      bool notify = false;
      {
        std::lock_guard lock(mutex_);
        reading_ = false;
        reads_done_ = true;
        notify = !finish_requested_;
      }
      if (notify) guarded([this] { on_reads_done(); });
      return;
    }
    guarded([this] { on_message(request_); });
    bool again = false;
    {
      std::lock_guard lock(mutex_);
      again = !reads_paused_ && !finish_requested_;
      reading_ = again;
    }
    // Inside a reaction the call cannot complete, so starting the read after unlocking is safe.
    if (again) start_read();
  }

  void OnWriteDone(bool ok) final {
    const detail::Reaction reaction(this, detail::Handoff::kWrite);
    const Response* next = nullptr;
    bool finish_now = false;
    bool writable = false;
    {
      std::lock_guard lock(mutex_);
      const auto after = queue_.write_done(ok);
      next = after.next;
      if (!ok && !finish_requested_) {
        finish_requested_ = true;
        final_status_ = grpc::Status(grpc::StatusCode::CANCELLED, "stream broken while writing");
      }
      writable = after.writable && !finish_requested_;
      finish_now = after.idle && finish_requested_ && take_finish_locked();
    }
    if (next != nullptr) start_write(next);
    if (finish_now) finish_call();
    if (writable) guarded([this] { on_writable(); });
  }

  void OnCancel() final {
    const detail::Reaction reaction(this, detail::Handoff::kStart);
    bool finish_now = false;
    {
      std::lock_guard lock(mutex_);
      cancelled_ = true;
      queue_.drop_pending();
      if (!finish_requested_) {
        finish_requested_ = true;
        final_status_ = grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
      }
      // Every RPC must be finished, cancelled ones too; a write in flight finishes it instead.
      finish_now = !queue_.writing() && take_finish_locked();
    }
    try {
      on_cancel();
    } catch (...) {
    }
    if (finish_now) finish_call();
  }

  void OnDone() final {
    const OurCode checked;
    SLAMCAST_HAPPENS_AFTER(detail::handoff_key(this, detail::Handoff::kStart));
    SLAMCAST_HAPPENS_AFTER(detail::handoff_key(this, detail::Handoff::kDone));
    try {
      on_done();
    } catch (...) {
    }
    // May destroy this object: nothing of it may be used after.
    std::shared_ptr<ServerBidiStream> self = std::move(self_);
    self.reset();
    SLAMCAST_HAPPENS_BEFORE(&detail::calls_done_key);
  }

  grpc::CallbackServerContext* context_;
  mutable std::mutex mutex_;
  detail::OutboundQueue<Response> queue_;
  Request request_;
  bool reading_ = false;
  bool reads_paused_ = false;
  bool reads_done_ = false;
  int starting_reads_ = 0;
  bool finish_requested_ = false;
  bool finish_deferred_ = false;
  bool finish_called_ = false;
  bool cancelled_ = false;
  grpc::Status final_status_;
  std::shared_ptr<ServerBidiStream> self_;
};

// Creates a server stream and starts reading; return `.get()` from the service method.
template <class Stream, class... Args>
std::shared_ptr<Stream> start_stream(Args&&... args) {
  auto stream = std::make_shared<Stream>(std::forward<Args>(args)...);
  stream->begin();
  return stream;
}

// The live streams of a service, for drain hooks ("finish every stream with UNAVAILABLE") and
// broadcasts. Holds weak references only.
template <class Stream>
class StreamRegistry {
 public:
  void add(const std::shared_ptr<Stream>& stream) {
    std::lock_guard lock(mutex_);
    prune_locked();
    streams_.push_back(stream);
  }

  // Calls fn(Stream&) for every stream still alive, outside the registry's lock.
  template <class Fn>
  void for_each(Fn&& fn) {
    std::vector<std::shared_ptr<Stream>> alive;
    {
      std::lock_guard lock(mutex_);
      prune_locked();
      for (const auto& weak : streams_) {
        if (auto stream = weak.lock()) alive.push_back(std::move(stream));
      }
    }
    for (const auto& stream : alive) fn(*stream);
  }

  void finish_all(const grpc::Status& status) {
    for_each([&](Stream& stream) { stream.finish(status); });
  }

  // Streams that are alive and not finishing.
  size_t open() {
    size_t n = 0;
    for_each([&](Stream& stream) { n += stream.closed() ? 0 : 1; });
    return n;
  }

 private:
  void prune_locked() {
    std::erase_if(streams_, [](const std::weak_ptr<Stream>& weak) { return weak.expired(); });
  }

  std::mutex mutex_;
  std::vector<std::weak_ptr<Stream>> streams_;
};

// ---------------------------------------------------------------------------------------------
// Client side. Create with std::make_shared, then start().

template <class Request, class Response>
class ClientBidiStream : public grpc::ClientBidiReactor<Request, Response>,
                         public std::enable_shared_from_this<ClientBidiStream<Request, Response>> {
 public:
  using RequestType = Request;
  using ResponseType = Response;
  using Attach = std::function<void(grpc::ClientContext*, grpc::ClientBidiReactor<Request, Response>*)>;

  explicit ClientBidiStream(QueueLimits limits = {}) : context_(new_for_grpc<grpc::ClientContext>()), queue_(limits) {}

  // Set deadline, metadata, compression here before start().
  grpc::ClientContext& context() { return *context_; }

  // Binds the call (`attach` calls e.g. stub->async()->Stream(context, reactor), nothing else) and
  // starts it. Messages sent before start() go out first.
  void start(const Attach& attach) {
    self_ = this->shared_from_this();
    {
      const GrpcCode grpc;
      attach(context_.get(), this);
    }
    const Request* first_write = nullptr;
    bool writes_done_now = false;
    {
      std::lock_guard lock(mutex_);
      started_ = true;
      reading_ = true;
      if (queue_.writing()) first_write = queue_.front();
      else if (writes_done_requested_) writes_done_now = start_writes_done_locked();
    }
    // The hold keeps the call open while sends, writes_done() and resumed reads may still come
    // from outside reactions; it goes once both directions are over.
    {
      const GrpcCode grpc;
      this->AddHold();
    }
    start_read();
    if (first_write != nullptr) start_write(first_write);
    if (writes_done_now) start_writes_done();
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kStart));
    const GrpcCode grpc;
    this->StartCall();
  }

  // Queues a message (see the top of this file). On kFull and kClosed `message` is untouched.
  SendResult send(Request&& message) {
    const Request* write_now = nullptr;
    SendResult result;
    {
      std::lock_guard lock(mutex_);
      if (writes_done_requested_) return SendResult::kClosed;
      result = queue_.push(message, &write_now);
      if (!started_) write_now = nullptr;  // start() writes it
    }
    if (write_now != nullptr) start_write(write_now);
    return result;
  }

  // Half-closes once the queued messages are written; later sends return kClosed.
  void writes_done() {
    bool now = false;
    {
      std::lock_guard lock(mutex_);
      if (writes_done_requested_) return;
      writes_done_requested_ = true;
      queue_.close();
      now = start_writes_done_locked();
    }
    if (now) start_writes_done();
  }

  // Cancels the call (thread-safe, idempotent); the stream ends with CANCELLED.
  void cancel() {
    bool release = false;
    {
      std::lock_guard lock(mutex_);
      cancel_requested_ = true;
      if (!reading_) reads_over_ = true;  // paused: no read will report the end
      queue_.drop_pending();
      writes_done_requested_ = true;
      release = release_hold_locked();
    }
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kDone));
    {
      const GrpcCode grpc;
      context_->TryCancel();
    }
    if (release) remove_hold();
  }

  void pause_reads() {
    std::lock_guard lock(mutex_);
    reads_paused_ = true;
  }

  void resume_reads() {
    {
      std::lock_guard lock(mutex_);
      if (!reads_paused_) return;
      reads_paused_ = false;
      if (reading_ || reads_over_) return;
      reading_ = true;  // the hold stays while a read is in flight
    }
    start_read();
  }

  bool done() const {
    std::lock_guard lock(mutex_);
    return done_;
  }
  // Blocks until the call is over (never call it from a reaction) and returns its status.
  grpc::Status wait() {
    std::unique_lock lock(mutex_);
    done_cv_.wait(lock, [&] { return done_; });
    return status_;
  }
  // As wait(), but gives up after `timeout` (nullopt).
  std::optional<grpc::Status> wait_for(std::chrono::milliseconds timeout) {
    std::unique_lock lock(mutex_);
    if (!done_cv_.wait_for(lock, timeout, [&] { return done_; })) return std::nullopt;
    return status_;
  }

  size_t queued() const {
    std::lock_guard lock(mutex_);
    return queue_.size();
  }
  size_t peak_queued() const {
    std::lock_guard lock(mutex_);
    return queue_.peak();
  }

 protected:
  // A message from the server (on a gRPC thread; must not block).
  virtual void on_message(Response& message) = 0;
  // The queue drained to half its limit after a send() returned kFull.
  virtual void on_writable() {}
  // The call is over (status as wait() returns it). Keep it short.
  virtual void on_done(const grpc::Status& status) {}

  // Ends the call from inside: cancels it, and wait()/on_done() report `status` instead of
  // CANCELLED.
  void fail(grpc::Status status) {
    {
      std::lock_guard lock(mutex_);
      if (!local_status_) local_status_ = std::move(status);
    }
    cancel();
  }

 private:
  template <class Hook>
  void guarded(Hook&& hook) {
    try {
      hook();
    } catch (...) {
      fail(to_status(std::current_exception()));
    }
  }

  void start_read() {
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kRead));
    const GrpcCode grpc;
    this->StartRead(&response_);
  }
  void start_write(const Request* message) {
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kWrite));
    const GrpcCode grpc;
    this->StartWrite(message);
  }
  void start_writes_done() {
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kWritesDone));
    const GrpcCode grpc;
    this->StartWritesDone();
  }
  // The last hold may end the call: OnDone can then run on another thread at once.
  void remove_hold() {
    SLAMCAST_HAPPENS_BEFORE(detail::handoff_key(this, detail::Handoff::kDone));
    const GrpcCode grpc;
    this->RemoveHold();
  }

  bool start_writes_done_locked() {
    if (!started_ || writes_done_started_ || queue_.writing() || reads_over_ || cancel_requested_) return false;
    writes_done_started_ = true;
    writes_done_in_flight_ = true;
    return true;
  }

  // The hold goes when nothing can be started from outside a reaction any more.
  bool release_hold_locked() {
    const bool writes_over = (writes_done_requested_ || reads_over_) && !queue_.writing() && !writes_done_in_flight_;
    if (!started_ || !hold_ || !reads_over_ || reading_ || !writes_over) return false;
    hold_ = false;
    return true;
  }

  void OnReadDone(bool ok) final {
    const detail::Reaction reaction(this, detail::Handoff::kRead);
    if (ok) {
      guarded([this] { on_message(response_); });
      bool again = false;
      {
        std::lock_guard lock(mutex_);
        again = !reads_paused_ && !cancel_requested_;
        reading_ = again;
        if (cancel_requested_) reads_over_ = true;
      }
      if (again) {
        start_read();
        return;
      }
      bool release = false;
      {
        std::lock_guard lock(mutex_);
        release = release_hold_locked();
      }
      if (release) remove_hold();
      return;
    }
    // The server ended the call (or it broke): nothing more to read or to write.
    bool release = false;
    {
      std::lock_guard lock(mutex_);
      reading_ = false;
      reads_over_ = true;
      queue_.drop_pending();
      release = release_hold_locked();
    }
    if (release) remove_hold();
  }

  void OnWriteDone(bool ok) final {
    const detail::Reaction reaction(this, detail::Handoff::kWrite);
    const Request* next = nullptr;
    bool writes_done_now = false;
    bool writable = false;
    bool release = false;
    {
      std::lock_guard lock(mutex_);
      const auto after = queue_.write_done(ok);
      next = after.next;
      writable = after.writable && !writes_done_requested_;
      if (after.idle && writes_done_requested_) writes_done_now = start_writes_done_locked();
      release = after.idle && release_hold_locked();
    }
    if (next != nullptr) start_write(next);
    if (writes_done_now) start_writes_done();
    if (writable) guarded([this] { on_writable(); });
    if (release) remove_hold();
  }

  void OnWritesDoneDone(bool ok) final {
    const detail::Reaction reaction(this, detail::Handoff::kWritesDone);
    bool release = false;
    {
      std::lock_guard lock(mutex_);
      writes_done_in_flight_ = false;
      release = release_hold_locked();
    }
    if (release) remove_hold();
  }

  void OnDone(const grpc::Status& status) final {
    const OurCode checked;
    SLAMCAST_HAPPENS_AFTER(detail::handoff_key(this, detail::Handoff::kStart));
    SLAMCAST_HAPPENS_AFTER(detail::handoff_key(this, detail::Handoff::kDone));
    {
      std::lock_guard lock(mutex_);
      status_ = local_status_ ? *local_status_ : status;
    }
    try {
      on_done(status_);
    } catch (...) {
    }
    {
      std::lock_guard lock(mutex_);
      done_ = true;
    }
    done_cv_.notify_all();
    // May destroy this object: nothing may follow.
    std::shared_ptr<ClientBidiStream> self = std::move(self_);
  }

  // Apart, so that its memory is gRPC's only (new_for_grpc).
  const std::unique_ptr<grpc::ClientContext> context_;
  mutable std::mutex mutex_;
  std::condition_variable done_cv_;
  detail::OutboundQueue<Request> queue_;
  Response response_;
  bool started_ = false;
  bool reading_ = false;
  bool reads_paused_ = false;
  bool reads_over_ = false;
  bool writes_done_requested_ = false;
  bool writes_done_started_ = false;
  bool writes_done_in_flight_ = false;
  bool cancel_requested_ = false;
  bool hold_ = true;
  bool done_ = false;
  std::optional<grpc::Status> local_status_;
  grpc::Status status_;
  std::shared_ptr<ClientBidiStream> self_;
};

}  // namespace slamcast::rpc
