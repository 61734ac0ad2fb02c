#pragma once
// One relayed stream: the client's call on the gateway (RelayStream) and the gateway's call to
// the backend (BackendCall), both carrying raw serialized messages. Each direction has one
// bounded queue (the receiving side's outbound queue); when it is full, the relay keeps the one
// message in hand and pauses reading from the sender until the queue drained to half.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/support/byte_buffer.h>
#include <prometheus/counter.h>
#include <prometheus/gauge.h>

#include "slamcast/gateway/backends.h"
#include "slamcast/gateway/token_bucket.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/stream.h"

namespace slamcast::gateway {

// What differs between the relayed services, and their metrics.
struct RelayedService {
  std::string label;  // "explore", "capture", "admin"
  rpc::Role role;
  // The scene id of a stream's first message; throws Error(kInvalidArgument) when it is not a
  // hello with a valid scene id.
  std::string (*scene_of_hello)(const grpc::ByteBuffer& first);
  Backends* backends;
  // Finish this service's streams at the start of a drain (clients resume elsewhere).
  bool finish_on_drain;
  prometheus::Counter* upstream_bytes;
  prometheus::Counter* downstream_bytes;
  prometheus::Gauge* active_streams;
  prometheus::Counter* backend_errors;
};

// The gateway's calls to backends that are alive. A call goes on a gRPC thread, after its last
// reaction; if it held the process's last channel then, gRPC 1.51 aborts (the callback queue is
// shut down from one of its own callbacks). So the gateway waits for its calls to be gone before
// it drops its connections.
class LiveCalls {
 public:
  // The first base (or member) of a call: it goes after the call's channel and context.
  class Token {
   public:
    explicit Token(std::shared_ptr<LiveCalls> owner);
    ~Token();
    Token(const Token&) = delete;
    Token& operator=(const Token&) = delete;

   private:
    std::shared_ptr<LiveCalls> owner_;
  };

  size_t count() const;
  // False when calls are still alive after `timeout`.
  bool wait_idle(std::chrono::milliseconds timeout);

 private:
  mutable std::mutex mutex_;
  std::condition_variable idle_;
  size_t count_ = 0;
};

// Shared by every stream of a gateway.
struct RelaySettings {
  std::shared_ptr<const rpc::TokenSecret> secret;
  // One counter per TokenError value.
  prometheus::Counter* auth_failures[7];
  double max_requests_per_second = 0;
  rpc::QueueLimits queue;
  std::shared_ptr<LiveCalls> backend_calls = std::make_shared<LiveCalls>();
};

class RelayStream;

class BackendCall : private LiveCalls::Token, public rpc::ClientBidiStream<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  BackendCall(const RelaySettings& settings, std::weak_ptr<RelayStream> relay, std::shared_ptr<grpc::Channel> channel)
      : Token(settings.backend_calls),
        ClientBidiStream(settings.queue),
        relay_(std::move(relay)),
        stub_(std::move(channel)) {}

  void open(const std::string& method);
  // Cancels on the gateway's behalf (client gone, limit, drain): not a backend error.
  void abandon();
  bool abandoned() const { return abandoned_.load(); }

 protected:
  void on_message(grpc::ByteBuffer& message) override;
  void on_writable() override;
  void on_done(const grpc::Status& status) override;

 private:
  std::weak_ptr<RelayStream> relay_;
  grpc::GenericStub stub_;
  std::atomic<bool> abandoned_{false};
};

class RelayStream : public rpc::ServerBidiStream<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  // `method`: the full method name, e.g. "/slamcast.v1.Explore/Stream", called on the backend.
  RelayStream(grpc::CallbackServerContext* context, const RelayedService* service, const RelaySettings* settings,
              std::string method);
  ~RelayStream() override;

  // Right after start_stream(): ends the call when its token is not valid.
  void check_token();
  // Drain: end the call with `status` and drop the backend call.
  void end(const grpc::Status& status);
  const RelayedService& service() const { return *service_; }

  // From the BackendCall.
  void forward_down(grpc::ByteBuffer& message, BackendCall& backend);
  void backend_writable();
  void backend_done(const grpc::Status& status, bool abandoned);

 protected:
  void on_message(grpc::ByteBuffer& message) override;
  void on_reads_done() override;
  void on_writable() override;
  void on_cancel() override;
  void on_done() override;

 private:
  void open_backend(grpc::ByteBuffer& hello);
  void forward_up(grpc::ByteBuffer& message);
  void drop_backend();
  std::shared_ptr<BackendCall> backend() const;

  const RelayedService* service_;
  const RelaySettings* settings_;
  const std::string method_;
  const std::string token_;
  const rpc::TokenCheck token_check_;
  TokenBucket bucket_;

  mutable std::mutex mutex_;  // backend_, client_gone_
  std::shared_ptr<BackendCall> backend_;
  bool client_gone_ = false;

  // The message in hand while the receiving queue is full, per direction; each mutex covers
  // "send, else keep and pause" against "writable: send what is kept, resume".
  std::mutex up_mutex_;
  std::optional<grpc::ByteBuffer> pending_up_;
  std::mutex down_mutex_;
  std::optional<grpc::ByteBuffer> pending_down_;
};

}  // namespace slamcast::gateway
