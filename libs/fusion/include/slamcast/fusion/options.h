#pragma once
// Options of a fusion pipeline (one per capture session).

#include <cstddef>
#include <cstdint>

#include "slamcast/core/device.h"
#include "slamcast/core/math.h"

namespace slamcast {
class ThreadPool;
}

namespace slamcast::fusion {

// Projective point-to-plane ICP against the model raycast from the previous pose.
struct TrackingOptions {
  // Gauss-Newton iterations per pyramid level, finest (640x480) first.
  int iterations[3] = {4, 6, 10};
  // Pairs farther apart than this (metres, per level, finest first) are outliers.
  float max_pair_distance[3] = {0.04f, 0.08f, 0.12f};
  // Pairs whose frame and model normals differ by more than this are dropped.
  float max_normal_angle_deg = 30.0f;
  // Stop a level once the update is below these (radians, metres): 0.1 mm is
  // far below the depth noise, and the finer levels refine what a coarse one
  // leaves (against 1e-5: the same trajectories on 7scenes-300 and the noisy
  // synthetic loop, a third fewer steps; docs/BENCHMARKS.md).
  float min_rotation_step = 1e-4f;
  float min_translation_step = 1e-4f;

  // Tracking is lost (the frame is not integrated, the pose stays) when:
  float min_inlier_ratio = 0.15f;   // inlier pairs / valid pixels at the finest level
  float max_residual = 0.02f;       // RMS point-to-plane residual (metres)
  float max_translation_jump = 0.20f;  // metres from the previous pose
  float max_rotation_jump_deg = 30.0f;
};

struct FusionOptions {
  float voxel_size = 0.005f;   // metres (5 or 10 mm)
  float truncation = 0.06f;    // metres: TSDF band half-width
  float min_depth = 0.1f;      // metres: depth outside [min, max] is ignored
  float max_depth = 4.0f;
  float max_weight = 128.0f;   // cap of the running-average weight

  // Voxel blocks the active pool (device memory on CUDA) holds, 6 KiB each.
  // The pool is allocated at construction on CUDA; on the CPU its pages are
  // touched only as blocks are used. Blocks beyond it live in host swap storage.
  uint32_t pool_blocks = uint32_t{1} << 19;
  // A resident block that has been outside the view frustum for this many
  // consecutive frames moves to host storage and is queued for streaming.
  uint32_t swap_out_frames = 30;
  // Host swap storage keeps memory for this many blocks paged in ahead of
  // swap-out (a background thread, started by the first swap-out), so that
  // the frame's copies into it do not page-fault; 0: memory is allocated and
  // faulted in as swap-out writes it.
  uint32_t host_reserve_blocks = 1024;

  // Prefetch of visible blocks into the stream set (paper section 4.1): when the
  // EMA of the stream-set size (time constant ema_tau) falls below
  // prefetch_threshold blocks and the last prefetch is prefetch_interval seconds
  // (frame timestamps) ago or more.
  double prefetch_threshold = 1024.0;
  double ema_tau = 5.0;
  double prefetch_interval = 5.0;

  Backend backend = Backend::kCpu;
  int cuda_device = 0;              // CUDA backend: which GPU
  ThreadPool* thread_pool = nullptr;  // CPU backend: nullptr = ThreadPool::shared()

  TrackingOptions tracking;
  // Pose of the first frame when the caller gives none.
  Pose initial_pose;

  // Throws Error(kInvalidArgument) naming the first bad field.
  void validate() const;
};

}  // namespace slamcast::fusion
