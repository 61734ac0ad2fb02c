#pragma once
// Projective point-to-plane ICP: each valid pixel of the current depth (one
// pyramid level) is moved by the pose estimate, projected into the model raycast
// of the reference pose, and paired with the model point and normal there. The
// linearised residual n . (p - q) gives one row of the Gauss-Newton system; the
// backends sum the rows, and common/icp_loop.h solves, updates and iterates.
//
// Update parametrisation: rotation about the current camera centre c, then a
// translation: p' = R_d (p - c) + c + t_d, so J = [(p - c) x n, n].

#include "common/volume.h"

namespace slamcast::fusion::detail {

inline constexpr int kPyramidLevels = 3;
// Depths of a 2x2 block further than this from its nearest valid depth are
// not averaged in (they belong to another surface).
inline constexpr float kPyramidDepthTolerance = 0.03f;

// Edge-preserving smoothing of the depth that tracking uses (not the depth that
// is integrated): sensor depth is quantised (Kinect v1: ~1 cm steps at 2 m), and
// normals from neighbouring raw pixels would be noise.
inline constexpr int kBilateralRadius = 2;
inline constexpr float kBilateralSigmaPixels = 2.0f;
inline constexpr float kBilateralSigmaDepth = 0.03f;  // metres

SLAMCAST_HD inline float bilateral_depth(const DepthView& depth, int x, int y) {
  const float d = depth.at(x, y);
  if (!(d > 0.0f)) return 0.0f;
  const float inv_space = -0.5f / (kBilateralSigmaPixels * kBilateralSigmaPixels);
  const float inv_depth = -0.5f / (kBilateralSigmaDepth * kBilateralSigmaDepth);
  float sum = 0.0f, weight = 0.0f;
  for (int dy = -kBilateralRadius; dy <= kBilateralRadius; ++dy) {
    const int yy = y + dy;
    if (yy < 0 || yy >= depth.height) continue;
    for (int dx = -kBilateralRadius; dx <= kBilateralRadius; ++dx) {
      const int xx = x + dx;
      if (xx < 0 || xx >= depth.width) continue;
      const float n = depth.at(xx, yy);
      if (!(n > 0.0f)) continue;
      const float dd = n - d;
      const float w = expf(static_cast<float>(dx * dx + dy * dy) * inv_space + dd * dd * inv_depth);
      sum += w * n;
      weight += w;
    }
  }
  return sum / weight;
}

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

// Depths of the two neighbours a normal is taken from may differ by this
// fraction of the depth; more is a discontinuity.
inline constexpr float kNormalMaxRelativeGap = 0.05f;

// Unit normal of the depth surface at (x, y) of one pyramid level in camera
// coordinates, facing the camera, from the four neighbours; false at borders,
// holes and discontinuities.
SLAMCAST_HD inline bool depth_normal(const DepthView& depth, const Intrinsics& k, int x, int y, Vec3f* normal) {
  if (x <= 0 || y <= 0 || x >= depth.width - 1 || y >= depth.height - 1) return false;
  const float d = depth.at(x, y), l = depth.at(x - 1, y), r = depth.at(x + 1, y), u = depth.at(x, y - 1),
              b = depth.at(x, y + 1);
  if (!(d > 0.0f && l > 0.0f && r > 0.0f && u > 0.0f && b > 0.0f)) return false;
  const float gap = kNormalMaxRelativeGap * d;
  if (fabsf(r - l) > gap || fabsf(b - u) > gap) return false;
  const float fx = static_cast<float>(x), fy = static_cast<float>(y);
  const Vec3f dx = k.unproject(fx + 1.0f, fy, r) - k.unproject(fx - 1.0f, fy, l);
  const Vec3f dy = k.unproject(fx, fy + 1.0f, b) - k.unproject(fx, fy - 1.0f, u);
  Vec3f n = normalized(cross(dx, dy));
  if (!(dot(n, n) > 0.5f)) return false;
  if (dot(n, k.unproject(fx, fy, d)) > 0.0f) n = -n;
  *normal = n;
  return true;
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
  const Vec3f* normals = nullptr;  // of the depth, camera coordinates, 0 where none
  Intrinsics intrinsics;
  Pose estimate;  // camera-to-world
  float max_distance = 0.1f;
  float min_normal_dot = 0.87f;  // cos of the largest angle between frame and model normal
};

// Sums of one weighted Gauss-Newton system: upper triangle of J^T W J (21), J^T W r (6),
// r^2 and the number of pairs.
inline constexpr int kIcpSums = 29;

struct IcpRow {
  float j[6];
  float r;
  float w;  // inverse variance of the depth, up to a constant
};

SLAMCAST_HD inline bool icp_row(const IcpReference& ref, const IcpLevel& in, int x, int y, IcpRow* row) {
  const int i_cur = y * in.depth.width + x;
  const float d = in.depth.data[i_cur];
  if (!(d > 0.0f)) return false;
  const Vec3f nc = in.normals[i_cur];
  if (!(dot(nc, nc) > 0.0f)) return false;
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
  if (dot(in.estimate.rotation * nc, n) < in.min_normal_dot) return false;
  const Vec3f c = cross(pw - in.estimate.translation, n);
  row->j[0] = c.x;
  row->j[1] = c.y;
  row->j[2] = c.z;
  row->j[3] = n.x;
  row->j[4] = n.y;
  row->j[5] = n.z;
  row->r = dot(n, diff);
  // Sensor noise grows with the square of the depth (structured light,
  // time of flight alike): unweighted, the far, noisy pixels pull the
  // estimate towards the previous pose.
  const float d2 = d * d;
  row->w = 1.0f / (d2 * d2);
  return true;
}

// Adds one row to sums[kIcpSums] (float or double accumulators).
template <class T>
SLAMCAST_HD SLAMCAST_FORCEINLINE void add_icp_row(T* sums, const IcpRow& row) {
  int k = 0;
  for (int a = 0; a < 6; ++a) {
    const float wa = row.w * row.j[a];
    for (int b = a; b < 6; ++b) sums[k++] += static_cast<T>(wa * row.j[b]);
  }
  for (int a = 0; a < 6; ++a) sums[21 + a] += static_cast<T>(row.w * row.j[a] * row.r);
  sums[27] += static_cast<T>(row.r * row.r);
  sums[28] += static_cast<T>(1);
}

}  // namespace slamcast::fusion::detail
