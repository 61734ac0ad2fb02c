#pragma once
// Which GPU a new capture session runs on. Pure bookkeeping (no CUDA calls), so the policy is
// unit-tested on machines without GPUs: the device with the fewest sessions among those with
// room for the session's memory, ties broken by the least reserved memory, then the lowest
// index. The same sequence of placements and releases always gives the same devices.

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

namespace slamcast::reconstruction {

struct GpuCapacity {
  int index = 0;             // CUDA device index
  uint64_t memory_bytes = 0;  // what sessions may use on it (free memory minus a reserve)
};

class GpuPlacement {
 public:
  GpuPlacement() = default;
  explicit GpuPlacement(std::vector<GpuCapacity> devices);

  // Reserves `memory_bytes` on the chosen device and returns its index; nullopt when no
  // device has that much left (or there is none). Thread-safe.
  std::optional<int> place(uint64_t memory_bytes);
  // Gives back a reservation made by place(). Thread-safe.
  void release(int device, uint64_t memory_bytes);

  size_t device_count() const { return devices_.size(); }
  int sessions(int device) const;
  uint64_t reserved_bytes(int device) const;

 private:
  struct Device {
    GpuCapacity capacity;
    int sessions = 0;
    uint64_t reserved = 0;
  };
  const Device* find(int device) const;

  mutable std::mutex mutex_;
  std::vector<Device> devices_;
};

// "cpu" or "cuda:<index>", as CaptureAccepted.backend and the sessions gauge's label say.
std::string backend_label(std::optional<int> cuda_device);

}  // namespace slamcast::reconstruction
