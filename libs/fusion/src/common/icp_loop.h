#pragma once
// The Gauss-Newton loop of tracking, shared by the CPU backend (a host loop) and
// the CUDA backend (the same steps in kernels, the loop state in device memory,
// so that a frame's ICP needs one readback): the 6x6 solve, the pose update,
// the convergence rule and the rules that stop the loop.
//
// In double precision throughout (the sums are doubles); the pose update ends
// in float, as the Pose does.

#include <cmath>

#include "common/icp.h"

namespace slamcast::fusion::detail {

// A reference raycast with fewer pixels than this fraction of the image: the
// model is not in view and ICP does not start.
inline constexpr double kMinReferenceFraction = 0.02;
// Fewer pairs than this cannot determine six parameters.
inline constexpr double kMinIcpPairs = 6.0;
// A pivot of the LDLT at or below this fraction of the largest diagonal entry of
// J^T W J: the scene does not constrain every degree of freedom (one plane, a
// corridor seen straight on), numerically. Well-conditioned frames (synthetic
// room, 7-Scenes) have smallest pivots above 5e-3 of the largest; the rounding
// of the float rows leaves 1e-7 or less in exactly degenerate ones.
inline constexpr double kMinIcpPivotRatio = 1e-6;

// The per-level schedule of one frame's loop. The pipeline fills every field
// from TrackingOptions, which holds the defaults.
struct IcpLoopOptions {
  int iterations[kPyramidLevels] = {};  // finest first
  float max_distance[kPyramidLevels] = {};
  float min_normal_dot = 0.0f;
  float min_rotation_step = 0.0f;     // radians
  float min_translation_step = 0.0f;  // metres
};

// Where one frame's loop stands.
struct IcpLoopState {
  Pose estimate;                // camera-to-world
  int32_t iterations = 0;       // Gauss-Newton steps taken (all levels)
  int32_t converged_level = -1;  // the level whose last step was small: its remaining steps are skipped
  uint32_t failed = 0;          // a system had too few pairs or was singular: the loop stopped
  uint32_t not_started = 0;     // too little model in view or no valid depth: no step was taken
};

SLAMCAST_HD inline IcpLoopState icp_loop_start(const Pose& initial, uint32_t reference_pixels, uint32_t valid_pixels,
                                               int width, int height) {
  IcpLoopState s;
  s.estimate = initial;
  const double image = static_cast<double>(width) * static_cast<double>(height);
  s.not_started = static_cast<double>(reference_pixels) < kMinReferenceFraction * image || valid_pixels == 0;
  return s;
}

// Whether the next step of `level` runs.
SLAMCAST_HD inline bool icp_level_active(const IcpLoopState& s, int level) {
  return !s.not_started && !s.failed && s.converged_level != level;
}

// Solves (J^T W J) x = -J^T W r of the sums by LDLT (the matrix is symmetric
// positive semi-definite: no pivoting is needed for stability, and constant
// indices keep the factors in registers on the device); false when a pivot
// shows the system is not clearly positive definite (kMinIcpPivotRatio) or the
// step is not finite.
SLAMCAST_HD inline bool solve_icp_system(const double sums[kIcpSums], double x[6]) {
  // The lower triangle of the matrix, then L below the diagonal and D on it.
  double a[6][6];
  int k = 0;
  for (int i = 0; i < 6; ++i) {
    for (int j = i; j < 6; ++j) a[j][i] = sums[k++];
  }
  double largest = 0.0;
  for (int i = 0; i < 6; ++i) largest = a[i][i] > largest ? a[i][i] : largest;
  const double min_pivot = kMinIcpPivotRatio * largest;
  for (int c = 0; c < 6; ++c) {
    double d = a[c][c];
    for (int m = 0; m < c; ++m) d -= a[c][m] * a[c][m] * a[m][m];
    if (!(d > min_pivot)) return false;  // also NaN
    a[c][c] = d;
    for (int i = c + 1; i < 6; ++i) {
      double v = a[i][c];
      for (int m = 0; m < c; ++m) v -= a[i][m] * a[c][m] * a[m][m];
      a[i][c] = v / d;
    }
  }
  double y[6];
  for (int i = 0; i < 6; ++i) {
    double v = -sums[21 + i];
    for (int j = 0; j < i; ++j) v -= a[i][j] * y[j];
    y[i] = v;
  }
  for (int i = 0; i < 6; ++i) y[i] /= a[i][i];
  for (int i = 5; i >= 0; --i) {
    double v = y[i];
    for (int j = i + 1; j < 6; ++j) v -= a[j][i] * y[j];
    y[i] = v;
  }
  for (int i = 0; i < 6; ++i) {
    if (!(y[i] - y[i] == 0.0)) return false;  // infinite or NaN
    x[i] = y[i];
  }
  return true;
}

// Rotation about the camera centre, then translation (see common/icp.h): the
// rotation vector step[0..2] turns the rotation, step[3..5] moves the centre.
// The product is re-orthonormalised through its unit quaternion.
SLAMCAST_HD inline Pose apply_icp_step(const Pose& pose, const double step[6]) {
  double r[3][3];
  const double angle = sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2]);
  if (angle > 0.0) {
    const double ax = step[0] / angle, ay = step[1] / angle, az = step[2] / angle;
    const double s = sin(angle), c = cos(angle), t = 1.0 - c;
    r[0][0] = t * ax * ax + c;
    r[1][1] = t * ay * ay + c;
    r[2][2] = t * az * az + c;
    r[0][1] = t * ax * ay - s * az;
    r[1][0] = t * ax * ay + s * az;
    r[0][2] = t * ax * az + s * ay;
    r[2][0] = t * ax * az - s * ay;
    r[1][2] = t * ay * az - s * ax;
    r[2][1] = t * ay * az + s * ax;
  } else {
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) r[i][j] = i == j ? 1.0 : 0.0;
    }
  }
  double m[3][3];
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      m[i][j] = r[i][0] * pose.rotation(0, j) + r[i][1] * pose.rotation(1, j) + r[i][2] * pose.rotation(2, j);
    }
  }
  // Quaternion (w, x, y, z) of m: from the trace, or from the largest diagonal entry.
  double q[4];
  const double trace = m[0][0] + m[1][1] + m[2][2];
  if (trace > 0.0) {
    const double t = sqrt(trace + 1.0), f = 0.5 / t;
    q[0] = 0.5 * t;
    q[1] = (m[2][1] - m[1][2]) * f;
    q[2] = (m[0][2] - m[2][0]) * f;
    q[3] = (m[1][0] - m[0][1]) * f;
  } else {
    int i = 0;
    if (m[1][1] > m[0][0]) i = 1;
    if (m[2][2] > m[i][i]) i = 2;
    const int j = (i + 1) % 3, k = (j + 1) % 3;
    const double t = sqrt(m[i][i] - m[j][j] - m[k][k] + 1.0), f = 0.5 / t;
    q[1 + i] = 0.5 * t;
    q[0] = (m[k][j] - m[j][k]) * f;
    q[1 + j] = (m[j][i] + m[i][j]) * f;
    q[1 + k] = (m[k][i] + m[i][k]) * f;
  }
  const double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  const double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
  const double out[3][3] = {{1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)},
                            {2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)},
                            {2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)}};
  Pose p;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) p.rotation(i, j) = static_cast<float>(out[i][j]);
  }
  p.translation = Vec3f{static_cast<float>(static_cast<double>(pose.translation.x) + step[3]),
                        static_cast<float>(static_cast<double>(pose.translation.y) + step[4]),
                        static_cast<float>(static_cast<double>(pose.translation.z) + step[5])};
  return p;
}

// One Gauss-Newton step of `level` from its sums: solve, update, and the
// convergence rule (the level's remaining steps are skipped once a step is small).
SLAMCAST_HD inline void icp_iterate(IcpLoopState& s, const double sums[kIcpSums], int level,
                                    const IcpLoopOptions& o) {
  ++s.iterations;
  double step[6];
  if (sums[28] < kMinIcpPairs || !solve_icp_system(sums, step)) {
    s.failed = 1;
    return;
  }
  s.estimate = apply_icp_step(s.estimate, step);
  const double rotation = sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2]);
  const double translation = sqrt(step[3] * step[3] + step[4] * step[4] + step[5] * step[5]);
  if (rotation < o.min_rotation_step && translation < o.min_translation_step) s.converged_level = level;
}

// The step parameters of `level` at the loop's current estimate.
SLAMCAST_HD inline IcpLevel icp_level_inputs(const IcpLoopOptions& o, int level, const Pose& estimate,
                                             DepthView depth, const Vec3f* normals, const Intrinsics& k) {
  IcpLevel in;
  in.depth = depth;
  in.normals = normals;
  in.intrinsics = k;
  in.estimate = estimate;
  in.max_distance = o.max_distance[level];
  in.min_normal_dot = o.min_normal_dot;
  return in;
}

}  // namespace slamcast::fusion::detail
