#include "slamcast/rpc/status.h"

#include <string>

namespace slamcast::rpc {

grpc::StatusCode to_grpc_code(ErrorCode code) {
  switch (code) {
    case ErrorCode::kInvalidArgument: return grpc::StatusCode::INVALID_ARGUMENT;
    case ErrorCode::kNotFound: return grpc::StatusCode::NOT_FOUND;
    case ErrorCode::kAlreadyExists: return grpc::StatusCode::ALREADY_EXISTS;
    case ErrorCode::kResourceExhausted: return grpc::StatusCode::RESOURCE_EXHAUSTED;
    case ErrorCode::kFailedPrecondition: return grpc::StatusCode::FAILED_PRECONDITION;
    case ErrorCode::kOutOfRange: return grpc::StatusCode::OUT_OF_RANGE;
    case ErrorCode::kDataLoss: return grpc::StatusCode::DATA_LOSS;
    case ErrorCode::kUnavailable: return grpc::StatusCode::UNAVAILABLE;
    case ErrorCode::kUnauthenticated: return grpc::StatusCode::UNAUTHENTICATED;
    case ErrorCode::kPermissionDenied: return grpc::StatusCode::PERMISSION_DENIED;
    case ErrorCode::kInternal: return grpc::StatusCode::INTERNAL;
  }
  return grpc::StatusCode::INTERNAL;
}

ErrorCode to_error_code(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::INVALID_ARGUMENT: return ErrorCode::kInvalidArgument;
    case grpc::StatusCode::NOT_FOUND: return ErrorCode::kNotFound;
    case grpc::StatusCode::ALREADY_EXISTS: return ErrorCode::kAlreadyExists;
    case grpc::StatusCode::RESOURCE_EXHAUSTED: return ErrorCode::kResourceExhausted;
    case grpc::StatusCode::FAILED_PRECONDITION: return ErrorCode::kFailedPrecondition;
    case grpc::StatusCode::OUT_OF_RANGE: return ErrorCode::kOutOfRange;
    case grpc::StatusCode::DATA_LOSS: return ErrorCode::kDataLoss;
    case grpc::StatusCode::UNAVAILABLE:
    case grpc::StatusCode::CANCELLED:
    case grpc::StatusCode::DEADLINE_EXCEEDED:
    case grpc::StatusCode::ABORTED: return ErrorCode::kUnavailable;
    case grpc::StatusCode::UNAUTHENTICATED: return ErrorCode::kUnauthenticated;
    case grpc::StatusCode::PERMISSION_DENIED: return ErrorCode::kPermissionDenied;
    default: return ErrorCode::kInternal;
  }
}

grpc::Status to_status(const Error& error) { return grpc::Status(to_grpc_code(error.code()), error.what()); }

std::optional<Error> to_error(const grpc::Status& status) {
  if (status.ok()) return std::nullopt;
  return Error(to_error_code(status.error_code()), status.error_message());
}

grpc::Status to_status(const std::exception& e) {
  if (const auto* error = dynamic_cast<const Error*>(&e)) return to_status(*error);
  return grpc::Status(grpc::StatusCode::INTERNAL, e.what());
}

grpc::Status to_status(const std::exception_ptr& e) {
  if (!e) return grpc::Status(grpc::StatusCode::INTERNAL, "no exception");
  try {
    std::rethrow_exception(e);
  } catch (const std::exception& caught) {
    return to_status(caught);
  } catch (...) {
    return grpc::Status(grpc::StatusCode::INTERNAL, "unknown exception");
  }
}

void throw_if_error(const grpc::Status& status, std::string_view context) {
  if (status.ok()) return;
  throw Error(to_error_code(status.error_code()), std::string(context) + ": " + status.error_message());
}

}  // namespace slamcast::rpc
