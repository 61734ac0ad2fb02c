#pragma once
// Capture.Stream: one capture device. The hello opens a session (SessionHost checks the
// limits and places it); frames, texture answers and the end of capture go to the session.
// Responses that must arrive (acks, requests, completion) wait in a small overflow queue when
// the call's outbound queue is full; a client that stops reading altogether is cut off.

#include <deque>
#include <memory>
#include <mutex>

#include "session.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/capture.grpc.pb.h"

namespace slamcast::reconstruction {

class SessionHost {
 public:
  virtual ~SessionHost() = default;
  // A new session for the hello (not started); throws Error: kInvalidArgument (bad hello),
  // kResourceExhausted (no capacity), kAlreadyExists (the scene is being captured).
  virtual std::shared_ptr<CaptureSession> open_session(const v1::CaptureHello& hello) = 0;
  virtual const ReconstructionConfig& config() const = 0;
};

class CaptureStream final : public rpc::ServerBidiStream<v1::CaptureRequest, v1::CaptureResponse> {
 public:
  CaptureStream(grpc::CallbackServerContext* context, SessionHost& host);
  ~CaptureStream() override;

  // From any thread.
  void deliver(v1::CaptureResponse&& message);

 protected:
  void on_message(v1::CaptureRequest& request) override;
  void on_reads_done() override;
  void on_writable() override;
  void on_cancel() override;
  void on_done() override;

 private:
  void accepted(const grpc::Status& status);
  void send_locked(v1::CaptureResponse&& message);

  SessionHost& host_;
  std::recursive_mutex mutex_;
  std::shared_ptr<CaptureSession> session_;
  bool greeted_ = false;
  bool ended_ = false;  // EndOfCapture seen
  std::deque<v1::CaptureResponse> overflow_;
};

}  // namespace slamcast::reconstruction
