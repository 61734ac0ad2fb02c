#pragma once
// Projective point-to-plane ICP: each valid pixel of the current depth (one
// pyramid level) is moved by the pose estimate, projected into the model raycast
// of the reference pose, and paired with the model point and normal there. The
// linearised residual n . (p - q) gives one row of the Gauss-Newton system; the
// host sums the rows (reduced per thread / per CUDA block) and solves 6x6.
//
// Update parametrisation: rotation about the current camera centre c, then a
// translation: p' = R_d (p - c) + c + t_d, so J = [(p - c) x n, n].

#include "common/volume.h"

namespace slamcast::fusion::detail {

inline constexpr int kPyramidLevels = 3;
// Depths of a 2x2 block further than this from its nearest valid depth are
// not averaged in (they belong to another surface).
inline constexpr float kPyramidDepthTolerance = 0.03f;

// Depth at (x, y) of the level below `fine` (half the size).
SLAMCAST_HD inline float downsample_depth(const DepthView& fine, int x, int y) {
  float v[4];
  v[0] = fine.at(2 * x, 2 * y);
  v[1] = fine.at(2 * x + 1, 2 * y);
  v[2] = fine.at(2 * x, 2 * y + 1);
  v[3] = fine.at(2 * x + 1, 2 * y + 1);
  float nearest = INFINITY;
  for (int i = 0; i < 4; ++i) {
    if (v[i] > 0.0f) nearest = min_f(nearest, v[i]);
  }
  if (nearest == INFINITY) return 0.0f;
  float sum = 0.0f;
  int count = 0;
  for (int i = 0; i < 4; ++i) {
    if (v[i] > 0.0f && v[i] - nearest <= kPyramidDepthTolerance) {
      sum += v[i];
      ++count;
    }
  }
  return sum / static_cast<float>(count);
}

// The model as seen from the reference pose: world points and normals per pixel.
struct IcpReference {
  const Vec3f* points = nullptr;
  const Vec3f* normals = nullptr;
  const float* depth = nullptr;  // 0 = no surface or no normal
  int width = 0;
  int height = 0;
  Intrinsics intrinsics;
  Pose world_to_camera;
};

struct IcpLevel {
  DepthView depth;
  Intrinsics intrinsics;
  Pose estimate;  // camera-to-world
  float max_distance = 0.1f;
  float min_normal_dot = 0.25f;  // cos of the largest angle between model normal and view ray
};

// Sums of one Gauss-Newton system: upper triangle of J^T J (21), J^T r (6),
// r^2 and the number of pairs.
inline constexpr int kIcpSums = 29;

struct IcpRow {
  float j[6];
  float r;
};

SLAMCAST_HD inline bool icp_row(const IcpReference& ref, const IcpLevel& in, int x, int y, IcpRow* row) {
  const float d = in.depth.at(x, y);
  if (!(d > 0.0f)) return false;
  const Vec3f pc = in.intrinsics.unproject(static_cast<float>(x), static_cast<float>(y), d);
  const Vec3f pw = in.estimate * pc;
  const Vec3f pr = ref.world_to_camera * pw;
  if (!(pr.z > 0.0f)) return false;
  const Intrinsics& k = ref.intrinsics;
  const int u = floor_to_int(k.fx * pr.x / pr.z + k.cx + 0.5f);
  const int v = floor_to_int(k.fy * pr.y / pr.z + k.cy + 0.5f);
  if (u < 0 || v < 0 || u >= ref.width || v >= ref.height) return false;
  const int i = v * ref.width + u;
  if (!(ref.depth[i] > 0.0f)) return false;
  const Vec3f q = ref.points[i];
  const Vec3f n = ref.normals[i];
  const Vec3f diff = pw - q;
  if (dot(diff, diff) > in.max_distance * in.max_distance) return false;
  const Vec3f eye = in.estimate.translation;
  const Vec3f to_eye = normalized(eye - pw);
  if (dot(n, to_eye) < in.min_normal_dot) return false;
  const Vec3f c = cross(pw - eye, n);
  row->j[0] = c.x;
  row->j[1] = c.y;
  row->j[2] = c.z;
  row->j[3] = n.x;
  row->j[4] = n.y;
  row->j[5] = n.z;
  row->r = dot(n, diff);
  return true;
}

// Adds one row to sums[kIcpSums] (float or double accumulators).
template <class T>
SLAMCAST_HD SLAMCAST_FORCEINLINE void add_icp_row(T* sums, const IcpRow& row) {
  int k = 0;
  for (int a = 0; a < 6; ++a) {
    for (int b = a; b < 6; ++b) sums[k++] += static_cast<T>(row.j[a] * row.j[b]);
  }
  for (int a = 0; a < 6; ++a) sums[21 + a] += static_cast<T>(row.j[a] * row.r);
  sums[27] += static_cast<T>(row.r * row.r);
  sums[28] += static_cast<T>(1);
}

}  // namespace slamcast::fusion::detail
