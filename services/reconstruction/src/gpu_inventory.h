#pragma once
// The GPUs sessions may use and how much memory each offers them.

#include <cstdint>
#include <vector>

#include "slamcast/reconstruction/placement.h"

namespace slamcast::reconstruction {

// Every usable CUDA device with its free memory minus `reserve_bytes` (empty without CUDA).
std::vector<GpuCapacity> probe_gpus(uint64_t reserve_bytes);

// GPU memory one session reserves: its block pool plus hash tables, images and pyramids.
uint64_t session_gpu_bytes(uint32_t pool_blocks);

}  // namespace slamcast::reconstruction
