#pragma once
// The one exception type of slamcast. Its code tells services which gRPC status
// to answer with, so a bad request never becomes a crash or a generic error.

#include <stdexcept>
#include <string>
#include <string_view>

namespace slamcast {

enum class ErrorCode {
  kInvalidArgument,     // malformed input: wrong sizes, corrupt payload, bad flag
  kNotFound,            // unknown scene, session or key
  kAlreadyExists,
  kResourceExhausted,   // a table or pool is full, a request is over its limit
  kFailedPrecondition,  // the call is not valid in the current state
  kOutOfRange,
  kDataLoss,            // stored data is unreadable
  kUnavailable,         // a backend or device is not reachable
  kUnauthenticated,
  kPermissionDenied,
  kInternal,            // a bug or an unexpected runtime failure
};

std::string_view to_string(ErrorCode code);

class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ErrorCode code() const noexcept { return code_; }

 private:
  ErrorCode code_;
};

[[noreturn]] void throw_error(ErrorCode code, const std::string& message);

// Throws Error(code, message) when the condition does not hold.
inline void require(bool condition, ErrorCode code, const char* message) {
  if (!condition) throw_error(code, message);
}

}  // namespace slamcast
