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

#if SLAMCAST_CORE_CUDA
bool cuda_compiled() { return true; }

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
int cuda_device_count() { return 0; }
std::string cuda_device_name(int) { return ""; }
#endif

bool cuda_available() { return cuda_device_count() > 0; }

}  // namespace slamcast
