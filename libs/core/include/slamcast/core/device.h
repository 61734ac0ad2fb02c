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

}  // namespace slamcast
