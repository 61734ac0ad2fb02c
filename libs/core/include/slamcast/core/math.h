#pragma once
// Small fixed-size vector and rigid-transform types usable in host and device
// code alike. Host code that needs linear algebra (solvers, decompositions)
// converts to Eigen; kernels use these directly.

#include <cmath>
#include <cstdint>

#include "slamcast/core/hd.h"

namespace slamcast {

struct Vec2f {
  float x = 0, y = 0;
};

struct Vec3i {
  int32_t x = 0, y = 0, z = 0;
  SLAMCAST_HD friend constexpr bool operator==(const Vec3i& a, const Vec3i& b) {
    return a.x == b.x && a.y == b.y && a.z == b.z;
  }
};

struct Vec3f {
  float x = 0, y = 0, z = 0;

  SLAMCAST_HD constexpr Vec3f operator+(const Vec3f& o) const { return {x + o.x, y + o.y, z + o.z}; }
  SLAMCAST_HD constexpr Vec3f operator-(const Vec3f& o) const { return {x - o.x, y - o.y, z - o.z}; }
  SLAMCAST_HD constexpr Vec3f operator-() const { return {-x, -y, -z}; }
  SLAMCAST_HD constexpr Vec3f operator*(float s) const { return {x * s, y * s, z * s}; }
  SLAMCAST_HD constexpr Vec3f operator/(float s) const { return {x / s, y / s, z / s}; }
  SLAMCAST_HD Vec3f& operator+=(const Vec3f& o) { x += o.x; y += o.y; z += o.z; return *this; }
  SLAMCAST_HD Vec3f& operator-=(const Vec3f& o) { x -= o.x; y -= o.y; z -= o.z; return *this; }
  SLAMCAST_HD Vec3f& operator*=(float s) { x *= s; y *= s; z *= s; return *this; }
  SLAMCAST_HD friend constexpr Vec3f operator*(float s, const Vec3f& v) { return v * s; }
  SLAMCAST_HD friend constexpr bool operator==(const Vec3f& a, const Vec3f& b) {
    return a.x == b.x && a.y == b.y && a.z == b.z;
  }
};

SLAMCAST_HD constexpr float dot(const Vec3f& a, const Vec3f& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
SLAMCAST_HD constexpr Vec3f cross(const Vec3f& a, const Vec3f& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
SLAMCAST_HD inline float norm(const Vec3f& a) { return sqrtf(dot(a, a)); }
SLAMCAST_HD inline Vec3f normalized(const Vec3f& a) {
  const float n = norm(a);
  return n > 0.0f ? a / n : Vec3f{};
}
SLAMCAST_HD constexpr Vec3f cwise_min(const Vec3f& a, const Vec3f& b) {
  return {a.x < b.x ? a.x : b.x, a.y < b.y ? a.y : b.y, a.z < b.z ? a.z : b.z};
}
SLAMCAST_HD constexpr Vec3f cwise_max(const Vec3f& a, const Vec3f& b) {
  return {a.x > b.x ? a.x : b.x, a.y > b.y ? a.y : b.y, a.z > b.z ? a.z : b.z};
}

// Row-major 3x3 matrix.
struct Mat3f {
  float m[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};

  SLAMCAST_HD static constexpr Mat3f identity() { return Mat3f{}; }
  SLAMCAST_HD constexpr float operator()(int r, int c) const { return m[3 * r + c]; }
  SLAMCAST_HD float& operator()(int r, int c) { return m[3 * r + c]; }
  SLAMCAST_HD constexpr Vec3f operator*(const Vec3f& v) const {
    return {m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z,
            m[6] * v.x + m[7] * v.y + m[8] * v.z};
  }
  SLAMCAST_HD constexpr Mat3f operator*(const Mat3f& o) const {
    Mat3f r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        r.m[3 * i + j] = m[3 * i] * o.m[j] + m[3 * i + 1] * o.m[3 + j] + m[3 * i + 2] * o.m[6 + j];
    return r;
  }
  SLAMCAST_HD constexpr Mat3f transposed() const {
    return Mat3f{{m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]}};
  }
};

// Rigid transform x' = R x + t. As a camera pose it maps camera coordinates to
// world coordinates (camera-to-world), the convention of TUM and 7-Scenes.
struct Pose {
  Mat3f rotation;
  Vec3f translation;

  SLAMCAST_HD static constexpr Pose identity() { return Pose{}; }
  SLAMCAST_HD constexpr Vec3f operator*(const Vec3f& p) const { return rotation * p + translation; }
  SLAMCAST_HD constexpr Pose operator*(const Pose& o) const {
    return Pose{rotation * o.rotation, rotation * o.translation + translation};
  }
  SLAMCAST_HD constexpr Pose inverse() const {
    const Mat3f rt = rotation.transposed();
    return Pose{rt, -(rt * translation)};
  }
  // Row-major 4x4 matrix (last row 0 0 0 1).
  static Pose from_matrix4(const double* m16) {
    Pose p;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) p.rotation(r, c) = static_cast<float>(m16[4 * r + c]);
    }
    p.translation = {static_cast<float>(m16[3]), static_cast<float>(m16[7]), static_cast<float>(m16[11])};
    return p;
  }
};

}  // namespace slamcast
