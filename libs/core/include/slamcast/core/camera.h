#pragma once
// Pinhole camera intrinsics. fy may be negative (ICL-NUIM's convention), which
// the formulas below handle without special cases.

#include <cstdint>

#include "slamcast/core/hd.h"
#include "slamcast/core/math.h"

namespace slamcast {

struct Intrinsics {
  int32_t width = 0;
  int32_t height = 0;
  float fx = 0, fy = 0, cx = 0, cy = 0;

  // Pixel coordinates (u right, v down) of a camera-space point with z > 0.
  SLAMCAST_HD constexpr Vec2f project(const Vec3f& p) const { return {fx * p.x / p.z + cx, fy * p.y / p.z + cy}; }
  // Camera-space point at depth z (metres) seen through pixel (u, v).
  SLAMCAST_HD constexpr Vec3f unproject(float u, float v, float z) const {
    return {(u - cx) * z / fx, (v - cy) * z / fy, z};
  }
  SLAMCAST_HD constexpr bool contains(float u, float v) const {
    return u >= 0.0f && v >= 0.0f && u <= static_cast<float>(width - 1) && v <= static_cast<float>(height - 1);
  }
  // Intrinsics of the image downsampled by 2^level (coarse-to-fine pyramids).
  SLAMCAST_HD constexpr Intrinsics downsampled(int level) const {
    const float s = 1.0f / static_cast<float>(1 << level);
    return Intrinsics{width >> level, height >> level, fx * s, fy * s, (cx + 0.5f) * s - 0.5f, (cy + 0.5f) * s - 0.5f};
  }
  constexpr bool valid() const { return width > 0 && height > 0 && fx != 0 && fy != 0; }
  friend constexpr bool operator==(const Intrinsics&, const Intrinsics&) = default;
};

}  // namespace slamcast
