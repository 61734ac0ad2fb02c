#include "slamcast/dataset/frame.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace slamcast::dataset {

void DepthConversion::validate() const {
  if (!(scale > 0.0f) || !std::isfinite(scale)) {
    throw_error(ErrorCode::kInvalidArgument, "depth scale must be positive and finite, got " + std::to_string(scale));
  }
  if (!(min_depth >= 0.0f) || !(max_depth >= min_depth)) {
    throw_error(ErrorCode::kInvalidArgument, "depth range [" + std::to_string(min_depth) + ", " +
                                                 std::to_string(max_depth) + "] is not a range of depths >= 0");
  }
}

float DepthConversion::to_metres(uint16_t raw) const {
  if (std::find(invalid_values.begin(), invalid_values.end(), raw) != invalid_values.end()) return 0.0f;
  const float z = static_cast<float>(raw) / scale;
  return z >= min_depth && z <= max_depth ? z : 0.0f;
}

void DepthConversion::to_metres(std::span<const uint16_t> raw, std::span<float> metres) const {
  if (raw.size() != metres.size()) {
    throw_error(ErrorCode::kInvalidArgument, "depth conversion of " + std::to_string(raw.size()) + " values into " +
                                                 std::to_string(metres.size()));
  }
  // A 64 Ki-entry validity bitmap keeps the inner loop free of the list search.
  std::vector<uint8_t> invalid(65536, 0);
  for (uint16_t v : invalid_values) invalid[v] = 1;
  for (size_t i = 0; i < raw.size(); ++i) {
    const uint16_t r = raw[i];
    const float z = static_cast<float>(r) / scale;  // as to_metres(uint16_t), bit for bit
    metres[i] = (!invalid[r] && z >= min_depth && z <= max_depth) ? z : 0.0f;
  }
}

DepthImage DepthConversion::to_metres(const RawDepthImage& raw) const {
  DepthImage out(raw.width(), raw.height());
  to_metres(raw.pixels(), out.pixels());
  return out;
}

uint16_t DepthConversion::to_raw(float metres) const {
  if (!(metres > 0.0f) || !std::isfinite(metres) || metres < min_depth || metres > max_depth) return 0;
  const float r = std::round(metres * scale);
  if (r < 1.0f || r > 65535.0f) return 0;
  const auto raw = static_cast<uint16_t>(r);
  return std::find(invalid_values.begin(), invalid_values.end(), raw) != invalid_values.end() ? 0 : raw;
}

RawDepthImage DepthConversion::to_raw(const DepthImage& metres) const {
  RawDepthImage out(metres.width(), metres.height());
  const float* in = metres.data();
  uint16_t* o = out.data();
  for (size_t i = 0; i < metres.pixel_count(); ++i) o[i] = to_raw(in[i]);
  return out;
}

size_t Frame::valid_depth_count() const {
  return static_cast<size_t>(std::count_if(depth.pixels().begin(), depth.pixels().end(), [](float z) { return z > 0.0f; }));
}

}  // namespace slamcast::dataset
