#pragma once
// Rendering of a SyntheticScene into RGB-D frames (exact depth by analytic ray
// casting, optional Kinect-like noise and holes) along a smooth camera path.
// Everything happens in memory; tum_writer.h writes a sequence to disk.

#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/dataset/frame.h"
#include "slamcast/dataset/frame_source.h"
#include "slamcast/dataset/synthetic_scene.h"
#include "slamcast/dataset/trajectory.h"

namespace slamcast::dataset {

// Kinect v1-like depth noise (Nguyen et al. 2012 axial model, disparity
// quantisation) and holes. Deterministic: the same seed, frame and pixel give the
// same noise, whatever the threading.
struct DepthNoise {
  bool enabled = false;
  // Axial standard deviation sigma(z) = sigma_base + sigma_quadratic * (z - sigma_offset)^2.
  float sigma_base = 0.0012f;
  float sigma_quadratic = 0.0019f;
  float sigma_offset = 0.4f;
  // Disparity quantisation: depth = focal_baseline / disparity with disparity
  // rounded to 1 / disparity_steps pixels. focal_baseline 0 means fx * 0.075 m
  // (Kinect v1 baseline); disparity_steps 0 turns quantisation off.
  float focal_baseline = 0.0f;  // pixel * metres
  int disparity_steps = 8;
  // Holes: no depth where the surface is seen at more than this angle from its
  // normal (grazing), and at random with the given probability.
  float grazing_angle_deg = 80.0f;
  float dropout_probability = 0.0f;
  uint64_t seed = 1;

  // The standard noisy sensor: everything above enabled, 1 % random dropouts.
  static DepthNoise kinect(uint64_t seed = 1);
  float sigma(float z) const { return sigma_base + sigma_quadratic * (z - sigma_offset) * (z - sigma_offset); }
};

struct RenderOptions {
  Intrinsics intrinsics{640, 480, 525.0f, 525.0f, 319.5f, 239.5f};
  DepthNoise noise;
  float min_depth = 0.0f;  // sensor range: depth outside becomes 0
  float max_depth = std::numeric_limits<float>::infinity();
  bool render_color = true;
};

// Per-pixel ground truth of one view, for tests.
struct RenderedSurface {
  Image<int32_t> surface;  // surface id, -1 where the ray hits nothing
  Image<Vec3f> normal;     // world-space unit normal
};

class SyntheticRenderer {
 public:
  // Throws kInvalidArgument for invalid intrinsics or noise parameters.
  SyntheticRenderer(const SyntheticScene& scene, const RenderOptions& options);

  const RenderOptions& options() const { return options_; }

  // Renders the view from `camera_to_world` into frame.depth / frame.color
  // (buffers reused) and sets frame.intrinsics. `noise_key` selects the noise
  // pattern (the frame number in a sequence). Rows are spread over `pool`
  // when given; one thread otherwise. Optional per-pixel truth in `truth`.
  void render(const Pose& camera_to_world, uint64_t noise_key, Frame& frame, ThreadPool* pool = nullptr,
              RenderedSurface* truth = nullptr) const;

 private:
  const SyntheticScene* scene_;
  RenderOptions options_;
};

// A smooth closed camera path inside the room: the camera moves along an
// ellipse around `center` at `speed`, bobbing in height, and looks across the
// room at a point that leads it on an inner ellipse.
struct CameraPath {
  Vec3f center{0.0f, 0.0f, 1.4f};
  float radius_x = 1.8f;
  float radius_y = 1.4f;
  float height_amplitude = 0.15f;
  float speed = 0.3f;             // metres per second (along the ellipse, approximately)
  float start_angle = 0.0f;       // radians on the ellipse
  float look_radius = 1.0f;       // radius of the inner ellipse of look-at points
  float look_lead = 2.3f;         // radians the look-at point leads the camera
  float look_height = -0.35f;     // height of the look-at point relative to center.z

  // Camera-to-world pose at time t (seconds). Camera axes: x right, y down, z forward.
  Pose pose_at(double t) const;
};

struct SyntheticOptions {
  RenderOptions render;
  CameraPath path;
  size_t frames = 300;
  double fps = 30.0;
  double start_time = 0.0;  // timestamp of frame 0, seconds
};

// A sequence of frames with exact ground-truth poses. Frame i is rendered at
// time start_time + i / fps with noise key i.
class SyntheticSequence : public FrameSource {
 public:
  // Throws kInvalidArgument for bad options or when the camera path comes
  // closer than 5 cm to a surface.
  explicit SyntheticSequence(const SyntheticOptions& options = {},
                             SyntheticScene scene = SyntheticScene::default_room());
  SyntheticSequence(const SyntheticSequence&) = delete;
  SyntheticSequence& operator=(const SyntheticSequence&) = delete;

  size_t size() const override { return options_.frames; }
  const Intrinsics& intrinsics() const override { return options_.render.intrinsics; }
  const SyntheticOptions& options() const { return options_; }
  const SyntheticScene& scene() const { return scene_; }
  const SyntheticRenderer& renderer() const { return renderer_; }

  double timestamp(size_t i) const;
  Pose pose(size_t i) const;
  std::vector<TimedPose> trajectory() const;

  // Frame i with its ground-truth pose, rendered on `pool` when given (one
  // thread otherwise); throws kOutOfRange for i >= size().
  Frame render(size_t i, ThreadPool* pool = nullptr) const;
  // Same, into an existing frame (its buffers are reused).
  void render_into(size_t i, Frame& frame, ThreadPool* pool = nullptr) const;
  // FrameSource: render_into on the calling thread.
  void read_into(size_t i, Frame& frame) const override { render_into(i, frame); }

 private:
  SyntheticOptions options_;
  SyntheticScene scene_;
  SyntheticRenderer renderer_;
};

}  // namespace slamcast::dataset
