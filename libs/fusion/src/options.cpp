#include "slamcast/fusion/options.h"

#include <cmath>
#include <string>

#include "slamcast/core/error.h"

namespace slamcast::fusion {
namespace {

void check(bool ok, const char* what) {
  if (!ok) throw_error(ErrorCode::kInvalidArgument, std::string("fusion options: ") + what);
}

bool finite_positive(double v) { return std::isfinite(v) && v > 0.0; }

}  // namespace

void FusionOptions::validate() const {
  check(finite_positive(voxel_size), "voxel_size must be positive");
  check(finite_positive(truncation), "truncation must be positive");
  check(truncation >= voxel_size, "truncation must be at least one voxel");
  check(std::isfinite(min_depth) && min_depth > 0.0f, "min_depth must be positive");
  check(std::isfinite(max_depth) && max_depth > min_depth, "max_depth must be larger than min_depth");
  check(std::isfinite(max_weight) && max_weight >= 1.0f, "max_weight must be at least 1");
  check(pool_blocks > 0 && pool_blocks < (uint32_t{1} << 31), "pool_blocks must be in [1, 2^31)");
  check(swap_out_frames > 0, "swap_out_frames must be positive");
  check(host_reserve_blocks < (uint32_t{1} << 31), "host_reserve_blocks must be below 2^31");
  check(std::isfinite(prefetch_threshold), "prefetch_threshold must be finite");
  check(finite_positive(ema_tau), "ema_tau must be positive");
  check(std::isfinite(prefetch_interval) && prefetch_interval >= 0.0, "prefetch_interval must not be negative");
  check(cuda_device >= 0, "cuda_device must not be negative");
  for (int l = 0; l < 3; ++l) {
    check(tracking.iterations[l] >= 0, "tracking iterations must not be negative");
    check(finite_positive(tracking.max_pair_distance[l]), "tracking max_pair_distance must be positive");
  }
  check(tracking.max_normal_angle_deg > 0.0f && tracking.max_normal_angle_deg <= 90.0f,
        "tracking max_normal_angle_deg must be in (0, 90]");
  check(tracking.min_inlier_ratio >= 0.0f && tracking.min_inlier_ratio <= 1.0f,
        "tracking min_inlier_ratio must be in [0, 1]");
  check(finite_positive(tracking.max_residual), "tracking max_residual must be positive");
  check(finite_positive(tracking.max_translation_jump), "tracking max_translation_jump must be positive");
  check(finite_positive(tracking.max_rotation_jump_deg), "tracking max_rotation_jump_deg must be positive");
}

}  // namespace slamcast::fusion
