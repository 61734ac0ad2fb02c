#pragma once
// Which compute backends this build and this machine offer.

#include <string>

namespace slamcast {

enum class Backend { kCpu, kCuda };

std::string_view to_string(Backend backend);
// Parses "cpu" / "cuda"; throws Error(kInvalidArgument) otherwise.
Backend parse_backend(std::string_view name);

// True when the CUDA backends were compiled in.
bool cuda_compiled();
// Number of usable CUDA devices (0 without CUDA support or without a GPU).
int cuda_device_count();
// cuda_compiled() && cuda_device_count() > 0.
bool cuda_available();
// Human-readable name of device `index`, or "" when there is none.
std::string cuda_device_name(int index);

// How a host thread waits for a CUDA device: kSpin polls (the lowest latency,
// but a core per waiting thread), kYield polls and yields its core between
// polls, kBlock sleeps until the device signals (the least CPU: many capture
// sessions per GPU, each with its own thread); kAuto leaves the driver's
// choice (it spins unless the process has more contexts than cores).
enum class CudaWait { kAuto, kSpin, kYield, kBlock };

std::string_view to_string(CudaWait wait);
// Parses "auto" / "spin" / "yield" / "block"; throws Error(kInvalidArgument) otherwise.
CudaWait parse_cuda_wait(std::string_view name);
// Sets how this process's threads wait for every CUDA device; does nothing
// without CUDA or a GPU. Throws Error(kInternal) when the driver refuses.
void set_cuda_wait(CudaWait wait);
// The mode of the calling thread's current device (kAuto without CUDA or a GPU).
CudaWait cuda_wait();

}  // namespace slamcast
