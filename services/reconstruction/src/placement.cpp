#include "slamcast/reconstruction/placement.h"

#include <tuple>

#include "slamcast/core/error.h"

namespace slamcast::reconstruction {

GpuPlacement::GpuPlacement(std::vector<GpuCapacity> devices) {
  for (const GpuCapacity& capacity : devices) {
    for (const Device& d : devices_) {
      if (d.capacity.index == capacity.index) {
        throw Error(ErrorCode::kInvalidArgument, "GPU " + std::to_string(capacity.index) + " listed twice");
      }
    }
    devices_.push_back(Device{capacity});
  }
}

std::optional<int> GpuPlacement::place(uint64_t memory_bytes) {
  std::lock_guard lock(mutex_);
  Device* best = nullptr;
  for (Device& d : devices_) {
    if (d.reserved > d.capacity.memory_bytes || memory_bytes > d.capacity.memory_bytes - d.reserved) continue;
    if (best == nullptr || std::tie(d.sessions, d.reserved, d.capacity.index) <
                               std::tie(best->sessions, best->reserved, best->capacity.index)) {
      best = &d;
    }
  }
  if (best == nullptr) return std::nullopt;
  ++best->sessions;
  best->reserved += memory_bytes;
  return best->capacity.index;
}

void GpuPlacement::release(int device, uint64_t memory_bytes) {
  std::lock_guard lock(mutex_);
  for (Device& d : devices_) {
    if (d.capacity.index != device) continue;
    if (d.sessions == 0 || d.reserved < memory_bytes) {
      throw Error(ErrorCode::kInternal, "GPU " + std::to_string(device) + ": release without a placement");
    }
    --d.sessions;
    d.reserved -= memory_bytes;
    return;
  }
  throw Error(ErrorCode::kInternal, "GPU " + std::to_string(device) + " is not managed here");
}

const GpuPlacement::Device* GpuPlacement::find(int device) const {
  for (const Device& d : devices_) {
    if (d.capacity.index == device) return &d;
  }
  return nullptr;
}

int GpuPlacement::sessions(int device) const {
  std::lock_guard lock(mutex_);
  const Device* d = find(device);
  return d ? d->sessions : 0;
}

uint64_t GpuPlacement::reserved_bytes(int device) const {
  std::lock_guard lock(mutex_);
  const Device* d = find(device);
  return d ? d->reserved : 0;
}

std::string backend_label(std::optional<int> cuda_device) {
  return cuda_device ? "cuda:" + std::to_string(*cuda_device) : "cpu";
}

}  // namespace slamcast::reconstruction
