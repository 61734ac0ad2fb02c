#include "capture_stream.h"

#include <spdlog/spdlog.h>

#include "slamcast/rpc/status.h"

namespace slamcast::reconstruction {
namespace {

constexpr size_t kMaxOverflow = 4096;

}  // namespace

CaptureStream::CaptureStream(grpc::CallbackServerContext* context, SessionHost& host)
    : ServerBidiStream(context, rpc::QueueLimits{256, 0}), host_(host) {}

CaptureStream::~CaptureStream() = default;

void CaptureStream::send_locked(v1::CaptureResponse&& message) {
  if (overflow_.empty()) {
    if (send(std::move(message)) != rpc::SendResult::kFull) return;
  }
  if (overflow_.size() >= kMaxOverflow) {
    finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "the capture client does not read its call"));
    return;
  }
  overflow_.push_back(std::move(message));
}

void CaptureStream::deliver(v1::CaptureResponse&& message) {
  std::lock_guard lock(mutex_);
  send_locked(std::move(message));
}

void CaptureStream::on_writable() {
  std::lock_guard lock(mutex_);
  while (!overflow_.empty()) {
    if (send(std::move(overflow_.front())) == rpc::SendResult::kFull) return;
    overflow_.pop_front();
  }
}

void CaptureStream::on_message(v1::CaptureRequest& request) {
  const auto arrival = Clock::now();
  std::shared_ptr<CaptureSession> session;
  {
    std::lock_guard lock(mutex_);
    if (!greeted_) {
      if (request.message_case() != v1::CaptureRequest::kHello) {
        throw Error(ErrorCode::kInvalidArgument, "the first message of a Capture call must be a CaptureHello");
      }
      greeted_ = true;
      session_ = host_.open_session(request.hello());
      // Frames wait (HTTP/2 flow control) until the session is ready.
      pause_reads();
      auto self = std::static_pointer_cast<CaptureStream>(shared_from_this());
      session_->start(self, [self](const grpc::Status& status) { self->accepted(status); });
      return;
    }
    session = session_;
  }
  switch (request.message_case()) {
    case v1::CaptureRequest::kFrame: session->submit(std::move(*request.mutable_frame()), arrival); return;
    case v1::CaptureRequest::kTexture: session->texture_answer(std::move(*request.mutable_texture())); return;
    case v1::CaptureRequest::kEnd: {
      std::lock_guard lock(mutex_);
      ended_ = true;
      session->end_of_capture(request.end().last_sequence());
      return;
    }
    default: {
      v1::CaptureResponse response;
      auto* error = response.mutable_error();
      error->set_code(static_cast<int32_t>(grpc::StatusCode::INVALID_ARGUMENT));
      error->set_message(request.message_case() == v1::CaptureRequest::kHello ? "a second CaptureHello in one call"
                                                                             : "an empty CaptureRequest");
      deliver(std::move(response));
      return;
    }
  }
}

void CaptureStream::accepted(const grpc::Status& status) {
  if (!status.ok()) {
    finish(status);
    return;
  }
  std::shared_ptr<CaptureSession> session;
  {
    std::lock_guard lock(mutex_);
    session = session_;
  }
  const ReconstructionConfig& config = host_.config();
  v1::CaptureResponse response;
  auto* accepted = response.mutable_accepted();
  accepted->set_session_id(session->id());
  accepted->set_voxel_size(session->params().fusion.voxel_size);
  accepted->set_truncation_distance(session->params().fusion.truncation);
  accepted->set_max_frames_in_flight(config.frame_queue);
  accepted->set_max_message_bytes(static_cast<uint64_t>(config.flags.server.max_message_bytes));
  accepted->set_backend(session->backend());
  deliver(std::move(response));
  resume_reads();
}

void CaptureStream::on_reads_done() {
  std::shared_ptr<CaptureSession> session;
  bool ended = false;
  {
    std::lock_guard lock(mutex_);
    session = session_;
    ended = ended_;
  }
  if (!session) {
    finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "the call ended before its CaptureHello"));
    return;
  }
  // After EndOfCapture the session finishes the call once the model server has everything.
  if (ended) return;
  session->detach();
  finish(grpc::Status::OK);
}

void CaptureStream::on_cancel() {
  std::shared_ptr<CaptureSession> session;
  {
    std::lock_guard lock(mutex_);
    session = session_;
  }
  if (session) session->detach();
}

void CaptureStream::on_done() {
  std::shared_ptr<CaptureSession> session;
  {
    std::lock_guard lock(mutex_);
    session = std::move(session_);
  }
  if (session) session->detach();
}

}  // namespace slamcast::reconstruction
