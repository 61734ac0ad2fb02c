#pragma once
// The RGB-D frame every source produces (dataset readers, the synthetic
// generator) and fusion consumes, and the conversion of raw 16-bit sensor depth
// to metres.

#include <cstdint>
#include <limits>
#include <optional>
#include <span>
#include <vector>

#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/dataset/image.h"

namespace slamcast::dataset {

// Raw depth value -> metres: raw / scale, and 0 (invalid) for the values in
// `invalid_values` and for depths outside [min_depth, max_depth].
struct DepthConversion {
  float scale = 1000.0f;  // raw units per metre: TUM and ICL-NUIM 5000, 7-Scenes 1000
  float min_depth = 0.0f;
  float max_depth = std::numeric_limits<float>::infinity();
  std::vector<uint16_t> invalid_values{0};

  // Throws kInvalidArgument unless scale > 0 and 0 <= min_depth <= max_depth.
  void validate() const;

  float to_metres(uint16_t raw) const;
  void to_metres(std::span<const uint16_t> raw, std::span<float> metres) const;
  DepthImage to_metres(const RawDepthImage& raw) const;

  // The inverse for writers and codecs: rounds to the nearest raw unit. Invalid
  // depths (0, negative, not finite, outside the range, or not representable in
  // 16 bits or equal to an invalid value) become 0.
  uint16_t to_raw(float metres) const;
  RawDepthImage to_raw(const DepthImage& metres) const;
};

struct Frame {
  int64_t index = 0;         // frame number in the source sequence (before slicing)
  double timestamp = 0.0;    // seconds (of the depth image)
  Intrinsics intrinsics;     // of depth and colour (registered, same size)
  DepthImage depth;          // metres, 0 = invalid
  ColorImage color;          // RGB8, same size as depth; empty when not available or not loaded
  std::optional<Pose> ground_truth;  // camera-to-world

  bool has_color() const { return !color.empty(); }
  size_t valid_depth_count() const;
};

}  // namespace slamcast::dataset
