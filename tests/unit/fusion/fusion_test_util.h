#pragma once
// Helpers of the fusion tests: scale, data folder, synthetic sequences, surface
// error against the analytic ground truth.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "slamcast/core/error.h"
#include "slamcast/dataset/synthetic_sequence.h"
#include "slamcast/fusion/pipeline.h"
#include "slamcast/fusion/surface.h"
#include "slamcast/testing/expect_error.h"

namespace slamcast::fusion::test {

// SLAMCAST_TEST_SCALE=small (sanitizers) asks for fewer and smaller frames.
inline bool small_scale() {
  const char* s = std::getenv("SLAMCAST_TEST_SCALE");
  return s && std::string(s) == "small";
}

// Test data (CI has it): $SLAMCAST_DATA_DIR, else ../shared/data beside the checkout.
inline std::filesystem::path data_dir() {
  if (const char* env = std::getenv("SLAMCAST_DATA_DIR"); env && *env) return env;
  return std::filesystem::path(SLAMCAST_SOURCE_DIR) / ".." / "shared" / "data";
}

inline Intrinsics vga() { return Intrinsics{640, 480, 525.0f, 525.0f, 319.5f, 239.5f}; }
inline Intrinsics qvga() { return vga().downsampled(1); }

inline dataset::SyntheticOptions synthetic_options(size_t frames, Intrinsics k = vga(), bool noise = false) {
  dataset::SyntheticOptions o;
  o.frames = frames;
  o.render.intrinsics = k;
  o.render.min_depth = 0.2f;
  o.render.max_depth = 5.0f;
  if (noise) o.render.noise = dataset::DepthNoise::kinect(7);
  return o;
}

inline FusionOptions cpu_options(float voxel_size) {
  FusionOptions o;
  o.voxel_size = voxel_size;
  o.pool_blocks = 1u << 17;
  o.max_depth = 5.0f;
  return o;
}

// A frame of a wall `depth` metres ahead on the optical axis, facing the camera
// or (slope s) turned about the vertical axis: z - s x = depth. The middle
// fraction `covered` of the image sees it, the rest is invalid.
inline dataset::Frame wall_frame(float depth, Intrinsics k = qvga(), double covered = 1.0, float slope = 0.0f) {
  dataset::Frame f;
  f.intrinsics = k;
  f.depth.resize(k.width, k.height, 0.0f);
  const int w = static_cast<int>(k.width * std::sqrt(covered)), h = static_cast<int>(k.height * std::sqrt(covered));
  for (int y = (k.height - h) / 2; y < (k.height + h) / 2; ++y) {
    for (int x = (k.width - w) / 2; x < (k.width + w) / 2; ++x) {
      f.depth(x, y) = depth / (1.0f - slope * (static_cast<float>(x) - k.cx) / k.fx);
    }
  }
  return f;
}

struct SurfaceError {
  double mean = 0;  // metres
  double max = 0;
  size_t points = 0;
};

// Distance of the model's surface points to the ground-truth surface.
inline SurfaceError surface_error(const std::vector<BlockRecord>& blocks, float voxel_size,
                                  const dataset::SyntheticScene& scene) {
  const std::vector<SurfacePoint> points = surface_points(blocks, voxel_size);
  SurfaceError e;
  for (const SurfacePoint& p : points) {
    const double d = std::abs(scene.signed_distance(p.position));
    e.mean += d;
    e.max = std::max(e.max, d);
  }
  e.points = points.size();
  if (!points.empty()) e.mean /= static_cast<double>(points.size());
  return e;
}

using slamcast::test_support::expect_error;

}  // namespace slamcast::fusion::test
