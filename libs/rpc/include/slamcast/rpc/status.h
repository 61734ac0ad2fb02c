#pragma once
// slamcast::Error <-> grpc::Status. Services answer with the status of the Error they caught;
// clients turn a failed call back into an Error, so the code survives the network both ways.

#include <exception>
#include <optional>
#include <string_view>

#include <grpcpp/support/status.h>

#include "slamcast/core/error.h"

namespace slamcast::rpc {

// One to one for every ErrorCode.
grpc::StatusCode to_grpc_code(ErrorCode code);

// The inverse of to_grpc_code; the gRPC codes without an ErrorCode of their own map to the
// nearest one (CANCELLED, DEADLINE_EXCEEDED and ABORTED to kUnavailable, since a retry may
// succeed; UNKNOWN and UNIMPLEMENTED to kInternal). OK has no error code and maps to kInternal:
// call it for failed statuses only (or use to_error).
ErrorCode to_error_code(grpc::StatusCode code);

// The status a service answers with for an Error.
grpc::Status to_status(const Error& error);

// The Error a failed call stands for; nullopt when the status is OK.
std::optional<Error> to_error(const grpc::Status& status);

// For catch blocks: Error keeps its code, any other exception becomes INTERNAL.
grpc::Status to_status(const std::exception& e);
grpc::Status to_status(const std::exception_ptr& e);

// Throws to_error(status), its message prefixed with `context`, when the status is not OK.
void throw_if_error(const grpc::Status& status, std::string_view context);

}  // namespace slamcast::rpc
