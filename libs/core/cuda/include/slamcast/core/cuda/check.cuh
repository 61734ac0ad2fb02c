#pragma once
// Checked CUDA calls: every runtime call and every launch goes through these, so
// a failure throws slamcast::Error with the call, file and line.

#include <cuda_runtime.h>

#include <string>

#include "slamcast/core/error.h"

namespace slamcast::cuda {

inline void check(cudaError_t status, const char* expr, const char* file, int line) {
  if (status == cudaSuccess) return;
  const ErrorCode code = status == cudaErrorMemoryAllocation ? ErrorCode::kResourceExhausted : ErrorCode::kInternal;
  throw Error(code, std::string("CUDA error '") + cudaGetErrorString(status) + "' in " + expr + " at " + file + ":" +
                        std::to_string(line));
}

}  // namespace slamcast::cuda

#define SLAMCAST_CUDA_CHECK(expr) ::slamcast::cuda::check((expr), #expr, __FILE__, __LINE__)
// After a kernel launch: reports launch-configuration errors at once.
#define SLAMCAST_CUDA_CHECK_LAUNCH() ::slamcast::cuda::check(cudaGetLastError(), "kernel launch", __FILE__, __LINE__)
