#include "gpu_inventory.h"

#include <spdlog/spdlog.h>

#include "slamcast/core/device.h"
#include "slamcast/core/voxel.h"

#if SLAMCAST_RECONSTRUCTION_CUDA
#include <cuda_runtime_api.h>
#endif

namespace slamcast::reconstruction {

std::vector<GpuCapacity> probe_gpus(uint64_t reserve_bytes) {
  std::vector<GpuCapacity> gpus;
#if SLAMCAST_RECONSTRUCTION_CUDA
  const int count = cuda_device_count();
  for (int i = 0; i < count; ++i) {
    size_t free_bytes = 0, total_bytes = 0;
    if (cudaSetDevice(i) != cudaSuccess || cudaMemGetInfo(&free_bytes, &total_bytes) != cudaSuccess) {
      cudaGetLastError();
      spdlog::warn("GPU {}: cannot read its memory; not used", i);
      continue;
    }
    const uint64_t usable = free_bytes > reserve_bytes ? free_bytes - reserve_bytes : 0;
    spdlog::info("GPU {} ({}): {:.1f} GiB free, {:.1f} GiB for sessions", i, cuda_device_name(i),
                 static_cast<double>(free_bytes) / (1 << 30), static_cast<double>(usable) / (1 << 30));
    gpus.push_back(GpuCapacity{i, usable});
  }
#else
  (void)reserve_bytes;
#endif
  return gpus;
}

uint64_t session_gpu_bytes(uint32_t pool_blocks) {
  // The pool, its hash index (~4 entries of 16 bytes per block) and ~64 MiB of frame buffers.
  return uint64_t{pool_blocks} * (sizeof(TsdfBlock) + 64) + (uint64_t{64} << 20);
}

}  // namespace slamcast::reconstruction
