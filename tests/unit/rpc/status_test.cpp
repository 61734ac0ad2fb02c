#include <gtest/gtest.h>

#include <stdexcept>

#include "slamcast/rpc/status.h"

namespace slamcast::rpc {
namespace {

constexpr ErrorCode kAllCodes[] = {
    ErrorCode::kInvalidArgument, ErrorCode::kNotFound,        ErrorCode::kAlreadyExists,
    ErrorCode::kResourceExhausted, ErrorCode::kFailedPrecondition, ErrorCode::kOutOfRange,
    ErrorCode::kDataLoss,        ErrorCode::kUnavailable,     ErrorCode::kUnauthenticated,
    ErrorCode::kPermissionDenied, ErrorCode::kInternal,
};

TEST(Status, EveryErrorCodeRoundTrips) {
  for (ErrorCode code : kAllCodes) {
    const grpc::Status status = to_status(Error(code, "boom"));
    EXPECT_EQ(status.error_message(), "boom");
    EXPECT_NE(status.error_code(), grpc::StatusCode::OK);
    const auto error = to_error(status);
    ASSERT_TRUE(error.has_value());
    EXPECT_EQ(error->code(), code) << to_string(code);
    EXPECT_STREQ(error->what(), "boom");
  }
}

TEST(Status, CodesMapOneToOne) {
  EXPECT_EQ(to_grpc_code(ErrorCode::kInvalidArgument), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(to_grpc_code(ErrorCode::kNotFound), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(to_grpc_code(ErrorCode::kResourceExhausted), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_EQ(to_grpc_code(ErrorCode::kUnauthenticated), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(to_grpc_code(ErrorCode::kPermissionDenied), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(to_grpc_code(ErrorCode::kDataLoss), grpc::StatusCode::DATA_LOSS);
  for (ErrorCode a : kAllCodes) {
    for (ErrorCode b : kAllCodes) {
      if (a != b) {
        EXPECT_NE(to_grpc_code(a), to_grpc_code(b));
      }
    }
  }
}

TEST(Status, CodesWithoutAnErrorCodeMapToTheNearest) {
  EXPECT_EQ(to_error_code(grpc::StatusCode::CANCELLED), ErrorCode::kUnavailable);
  EXPECT_EQ(to_error_code(grpc::StatusCode::DEADLINE_EXCEEDED), ErrorCode::kUnavailable);
  EXPECT_EQ(to_error_code(grpc::StatusCode::ABORTED), ErrorCode::kUnavailable);
  EXPECT_EQ(to_error_code(grpc::StatusCode::UNKNOWN), ErrorCode::kInternal);
  EXPECT_EQ(to_error_code(grpc::StatusCode::UNIMPLEMENTED), ErrorCode::kInternal);
}

TEST(Status, OkIsNoError) { EXPECT_FALSE(to_error(grpc::Status::OK).has_value()); }

TEST(Status, ExceptionsBecomeStatuses) {
  EXPECT_EQ(to_status(Error(ErrorCode::kNotFound, "no scene")).error_code(), grpc::StatusCode::NOT_FOUND);
  const std::runtime_error plain("plain");
  const grpc::Status internal = to_status(static_cast<const std::exception&>(plain));
  EXPECT_EQ(internal.error_code(), grpc::StatusCode::INTERNAL);
  EXPECT_EQ(internal.error_message(), "plain");
  const Error error(ErrorCode::kOutOfRange, "far");
  EXPECT_EQ(to_status(static_cast<const std::exception&>(error)).error_code(), grpc::StatusCode::OUT_OF_RANGE);
  EXPECT_EQ(to_status(std::make_exception_ptr(Error(ErrorCode::kDataLoss, "x"))).error_code(),
            grpc::StatusCode::DATA_LOSS);
  EXPECT_EQ(to_status(std::make_exception_ptr(42)).error_code(), grpc::StatusCode::INTERNAL);
}

TEST(Status, ThrowIfErrorKeepsTheCode) {
  EXPECT_NO_THROW(throw_if_error(grpc::Status::OK, "call"));
  try {
    throw_if_error(grpc::Status(grpc::StatusCode::PERMISSION_DENIED, "wrong scene"), "Explore");
    FAIL() << "no exception";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kPermissionDenied);
    EXPECT_STREQ(e.what(), "Explore: wrong scene");
  }
}

}  // namespace
}  // namespace slamcast::rpc
