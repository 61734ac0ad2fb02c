#include "slamcast/core/device.h"

#include <gtest/gtest.h>

#include "slamcast/core/error.h"
#include "slamcast/testing/expect_error.h"

namespace slamcast {
namespace {

TEST(CudaWaitNames, RoundTripAndRejectTheRest) {
  for (CudaWait w : {CudaWait::kAuto, CudaWait::kSpin, CudaWait::kYield, CudaWait::kBlock}) {
    EXPECT_EQ(parse_cuda_wait(to_string(w)), w) << to_string(w);
  }
  test_support::expect_error([] { parse_cuda_wait("busy"); }, ErrorCode::kInvalidArgument,
                             "unknown CUDA wait mode 'busy' (expected auto, spin, yield or block)");
  test_support::expect_error([] { parse_cuda_wait("Spin"); }, ErrorCode::kInvalidArgument, "'Spin'");
}

// Without a GPU the mode is the driver's and setting one changes nothing.
TEST(CudaWaitNames, WithoutAGpuNothingIsSet) {
  if (cuda_available()) GTEST_SKIP() << "a GPU is present: fusion_gpu_tests checks the modes there";
  set_cuda_wait(CudaWait::kBlock);
  EXPECT_EQ(cuda_wait(), CudaWait::kAuto);
}

}  // namespace
}  // namespace slamcast
