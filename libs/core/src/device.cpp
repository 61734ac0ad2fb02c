#include "slamcast/core/device.h"

#include "slamcast/core/error.h"

#if SLAMCAST_CORE_CUDA
#include <cuda_runtime_api.h>
#endif

namespace slamcast {

std::string_view to_string(Backend backend) { return backend == Backend::kCpu ? "cpu" : "cuda"; }

Backend parse_backend(std::string_view name) {
  if (name == "cpu") return Backend::kCpu;
  if (name == "cuda") return Backend::kCuda;
  throw Error(ErrorCode::kInvalidArgument, "unknown backend '" + std::string(name) + "' (expected cpu or cuda)");
}

std::string_view to_string(CudaWait wait) {
  switch (wait) {
    case CudaWait::kAuto: return "auto";
    case CudaWait::kSpin: return "spin";
    case CudaWait::kYield: return "yield";
    case CudaWait::kBlock: return "block";
  }
  return "auto";
}

CudaWait parse_cuda_wait(std::string_view name) {
  for (CudaWait w : {CudaWait::kAuto, CudaWait::kSpin, CudaWait::kYield, CudaWait::kBlock}) {
    if (name == to_string(w)) return w;
  }
  throw Error(ErrorCode::kInvalidArgument,
              "unknown CUDA wait mode '" + std::string(name) + "' (expected auto, spin, yield or block)");
}

#if SLAMCAST_CORE_CUDA
bool cuda_compiled() { return true; }

void set_cuda_wait(CudaWait wait) {
  const unsigned flags = wait == CudaWait::kSpin    ? cudaDeviceScheduleSpin
                         : wait == CudaWait::kYield ? cudaDeviceScheduleYield
                         : wait == CudaWait::kBlock ? cudaDeviceScheduleBlockingSync
                                                    : cudaDeviceScheduleAuto;
  int current = 0;
  const bool had_current = cudaGetDevice(&current) == cudaSuccess;
  for (int d = 0; d < cuda_device_count(); ++d) {
    // Replaces the flags of a device whose context already exists too (CUDA 12 and later).
    const cudaError_t e = cudaSetDevice(d) == cudaSuccess ? cudaSetDeviceFlags(flags) : cudaGetLastError();
    if (e != cudaSuccess) {
      cudaGetLastError();
      throw Error(ErrorCode::kInternal, "CUDA device " + std::to_string(d) + " refused wait mode " +
                                            std::string(to_string(wait)) + ": " + cudaGetErrorString(e));
    }
  }
  if (had_current) cudaSetDevice(current);
}

CudaWait cuda_wait() {
  unsigned flags = 0;
  if (cuda_device_count() == 0 || cudaGetDeviceFlags(&flags) != cudaSuccess) {
    cudaGetLastError();
    return CudaWait::kAuto;
  }
  switch (flags & cudaDeviceScheduleMask) {
    case cudaDeviceScheduleSpin: return CudaWait::kSpin;
    case cudaDeviceScheduleYield: return CudaWait::kYield;
    case cudaDeviceScheduleBlockingSync: return CudaWait::kBlock;
    default: return CudaWait::kAuto;
  }
}

int cuda_device_count() {
  int count = 0;
  if (cudaGetDeviceCount(&count) != cudaSuccess) {
    cudaGetLastError();  // clear the sticky "no device" error
    return 0;
  }
  return count;
}

std::string cuda_device_name(int index) {
  cudaDeviceProp prop{};
  if (index < 0 || index >= cuda_device_count() || cudaGetDeviceProperties(&prop, index) != cudaSuccess) return "";
  return prop.name;
}
#else
bool cuda_compiled() { return false; }
void set_cuda_wait(CudaWait) {}
CudaWait cuda_wait() { return CudaWait::kAuto; }
int cuda_device_count() { return 0; }
std::string cuda_device_name(int) { return ""; }
#endif

bool cuda_available() { return cuda_device_count() > 0; }

}  // namespace slamcast
