#pragma once
// Exact distances, ray intersections and normals of the analytic primitives of
// SyntheticScene, shared by the scene queries and the renderer. Directions need
// not be unit length: t is in units of the direction.

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "slamcast/core/math.h"
#include "slamcast/dataset/synthetic_scene.h"

namespace slamcast::dataset::geometry {

inline float max3(float a, float b, float c) { return std::max(a, std::max(b, c)); }
inline Vec3f cwise_abs(const Vec3f& v) { return {std::abs(v.x), std::abs(v.y), std::abs(v.z)}; }
inline Vec3f positive_part(const Vec3f& v) { return {std::max(v.x, 0.0f), std::max(v.y, 0.0f), std::max(v.z, 0.0f)}; }

// Rotation about z by -yaw (world -> box frame) and back, as (cos, sin).
inline Vec3f rotate_z(const Vec3f& v, float c, float s) { return {c * v.x - s * v.y, s * v.x + c * v.y, v.z}; }

// Signed distance of an axis-aligned box centred at the origin with half size h.
inline float box_distance(const Vec3f& p, const Vec3f& h) {
  const Vec3f q = cwise_abs(p) - h;
  return norm(positive_part(q)) + std::min(max3(q.x, q.y, q.z), 0.0f);
}

// Outward normal of that box at (or nearest to) p.
inline Vec3f box_normal(const Vec3f& p, const Vec3f& h) {
  const Vec3f q = cwise_abs(p) - h;
  const Vec3f sign{p.x < 0 ? -1.0f : 1.0f, p.y < 0 ? -1.0f : 1.0f, p.z < 0 ? -1.0f : 1.0f};
  const Vec3f out = positive_part(q);
  if (out.x > 0 || out.y > 0 || out.z > 0) return normalized(Vec3f{out.x * sign.x, out.y * sign.y, out.z * sign.z});
  if (q.x >= q.y && q.x >= q.z) return {sign.x, 0, 0};
  if (q.y >= q.z) return {0, sign.y, 0};
  return {0, 0, sign.z};
}

inline float oriented_box_distance(const Box& b, const Vec3f& p) {
  const float c = std::cos(b.yaw), s = std::sin(b.yaw);
  return box_distance(rotate_z(p - b.center, c, -s), b.half_size);
}

inline float sphere_distance(const Sphere& s, const Vec3f& p) { return norm(p - s.center) - s.radius; }

inline float cylinder_distance(const Cylinder& c, const Vec3f& p) {
  const float dx = p.x - c.center.x, dy = p.y - c.center.y;
  const float a = std::sqrt(dx * dx + dy * dy) - c.radius;
  const float b = std::abs(p.z - c.center.z) - c.half_height;
  const float oa = std::max(a, 0.0f), ob = std::max(b, 0.0f);
  return std::min(std::max(a, b), 0.0f) + std::sqrt(oa * oa + ob * ob);
}

inline Vec3f cylinder_normal(const Cylinder& c, const Vec3f& p) {
  const float dx = p.x - c.center.x, dy = p.y - c.center.y;
  const float rho = std::sqrt(dx * dx + dy * dy);
  const Vec3f radial = rho > 0 ? Vec3f{dx / rho, dy / rho, 0} : Vec3f{1, 0, 0};
  const Vec3f axial{0, 0, p.z >= c.center.z ? 1.0f : -1.0f};
  const float a = rho - c.radius;
  const float b = std::abs(p.z - c.center.z) - c.half_height;
  if (a > 0 || b > 0) return normalized(radial * std::max(a, 0.0f) + axial * std::max(b, 0.0f));
  return a > b ? radial : axial;
}

// Room interior: signed distance positive inside, and the nearest face (0-5).
inline float room_distance(const Vec3f& lo, const Vec3f& hi, const Vec3f& p, int* face) {
  const Vec3f c = (lo + hi) * 0.5f, h = (hi - lo) * 0.5f;
  const Vec3f d = p - c;
  const Vec3f q = cwise_abs(d) - h;
  if (face) {
    if (q.x >= q.y && q.x >= q.z) *face = d.x < 0 ? 0 : 1;
    else if (q.y >= q.z) *face = d.y < 0 ? 2 : 3;
    else *face = d.z < 0 ? 4 : 5;
  }
  return -box_distance(d, h);
}

inline Vec3f room_face_normal(int face) {
  switch (face) {
    case 0: return {1, 0, 0};
    case 1: return {-1, 0, 0};
    case 2: return {0, 1, 0};
    case 3: return {0, -1, 0};
    case 4: return {0, 0, 1};
    default: return {0, 0, -1};
  }
}

// Exit of a ray from inside the room: the face and t (t_best unchanged if none).
inline void intersect_room(const Vec3f& lo, const Vec3f& hi, const Vec3f& o, const Vec3f& d, float& t_best,
                           int& face) {
  const float o_[3] = {o.x, o.y, o.z}, d_[3] = {d.x, d.y, d.z};
  const float lo_[3] = {lo.x, lo.y, lo.z}, hi_[3] = {hi.x, hi.y, hi.z};
  for (int axis = 0; axis < 3; ++axis) {
    if (d_[axis] > 0) {
      const float t = (hi_[axis] - o_[axis]) / d_[axis];
      if (t < t_best) { t_best = t; face = 2 * axis + 1; }
    } else if (d_[axis] < 0) {
      const float t = (lo_[axis] - o_[axis]) / d_[axis];
      if (t < t_best) { t_best = t; face = 2 * axis; }
    }
  }
}

// Sphere entry in (t_min, t_best): updates t_best and returns true on a hit.
// In double, with the discriminant formed from the distance of the centre to
// the ray (r^2 - |h|^2) rather than b^2 - ac: float loses ~1e-5 m near the
// silhouette otherwise.
inline bool intersect_sphere(const Sphere& s, const Vec3f& o, const Vec3f& d, float t_min, float& t_best) {
  const double dx = d.x, dy = d.y, dz = d.z;
  const double len = std::sqrt(dx * dx + dy * dy + dz * dz);
  const double ux = dx / len, uy = dy / len, uz = dz / len;
  const double ox = double(o.x) - s.center.x, oy = double(o.y) - s.center.y, oz = double(o.z) - s.center.z;
  const double b = ox * ux + oy * uy + oz * uz;
  const double hx = ox - ux * b, hy = oy - uy * b, hz = oz - uz * b;  // centre to the closest point of the line
  const double disc = double(s.radius) * s.radius - (hx * hx + hy * hy + hz * hz);
  if (disc < 0) return false;
  const auto t = static_cast<float>((-b - std::sqrt(disc)) / len);
  if (t > t_min && t < t_best) {
    t_best = t;
    return true;
  }
  return false;
}

// Box entry given the ray in the box frame (local origin and direction).
inline bool intersect_box_local(const Vec3f& h, const Vec3f& o, const Vec3f& d, float t_min, float& t_best,
                                int& axis_out) {
  const float o_[3] = {o.x, o.y, o.z}, d_[3] = {d.x, d.y, d.z}, h_[3] = {h.x, h.y, h.z};
  float t_near = -1e30f, t_far = 1e30f;
  int axis_near = 0;
  for (int axis = 0; axis < 3; ++axis) {
    if (d_[axis] == 0) {
      if (std::abs(o_[axis]) > h_[axis]) return false;
      continue;
    }
    const float inv = 1.0f / d_[axis];
    float t1 = (-h_[axis] - o_[axis]) * inv, t2 = (h_[axis] - o_[axis]) * inv;
    if (t1 > t2) std::swap(t1, t2);
    if (t1 > t_near) { t_near = t1; axis_near = axis; }
    t_far = std::min(t_far, t2);
  }
  if (t_near > t_far || !(t_near > t_min) || !(t_near < t_best)) return false;
  t_best = t_near;
  axis_out = axis_near;
  return true;
}

// Normal (world) of the box face entered along axis by local direction d.
inline Vec3f box_entry_normal(int axis, const Vec3f& local_d, float c, float s) {
  Vec3f n{};
  if (axis == 0) n.x = local_d.x > 0 ? -1.0f : 1.0f;
  else if (axis == 1) n.y = local_d.y > 0 ? -1.0f : 1.0f;
  else n.z = local_d.z > 0 ? -1.0f : 1.0f;
  return rotate_z(n, c, s);
}

// Capped cylinder entry; `cap` tells whether the hit is on a cap.
inline bool intersect_cylinder(const Cylinder& cy, const Vec3f& o, const Vec3f& d, float t_min, float& t_best,
                               bool& cap) {
  const float ox = o.x - cy.center.x, oy = o.y - cy.center.y, oz = o.z - cy.center.z;
  bool hit = false;
  const float a = d.x * d.x + d.y * d.y;
  if (a > 0) {
    // As for the sphere, in the xy plane and in double.
    const double len = std::sqrt(double(d.x) * d.x + double(d.y) * d.y);
    const double ux = d.x / len, uy = d.y / len;
    const double px = double(o.x) - cy.center.x, py = double(o.y) - cy.center.y;
    const double b = px * ux + py * uy;
    const double hx = px - ux * b, hy = py - uy * b;
    const double disc = double(cy.radius) * cy.radius - (hx * hx + hy * hy);
    if (disc >= 0) {
      const auto t = static_cast<float>((-b - std::sqrt(disc)) / len);
      if (t > t_min && t < t_best && std::abs(oz + t * d.z) <= cy.half_height) {
        t_best = t;
        cap = false;
        hit = true;
      }
    }
  }
  if (d.z != 0 && std::abs(oz) > cy.half_height) {
    const float zc = oz > 0 ? cy.half_height : -cy.half_height;
    const float t = (zc - oz) / d.z;
    if (t > t_min && t < t_best) {
      const float x = ox + t * d.x, y = oy + t * d.y;
      if (x * x + y * y <= cy.radius * cy.radius) {
        t_best = t;
        cap = true;
        hit = true;
      }
    }
  }
  return hit;
}

// Smooth periodic wave in [-1, 1] (a smoothed triangle wave: cheap and C1).
// The phase is shifted by a whole number of periods so that truncation is floor
// (valid for |x| < 4096 periods).
inline float smooth_wave(float x) {
  const float shifted = x + 4096.0f;
  const float f = shifted - static_cast<float>(static_cast<int32_t>(shifted));
  const float tri = 1.0f - 4.0f * std::abs(f - 0.5f);
  return tri * (1.5f - 0.5f * tri * tri);
}

// Blend weight in [0, 1] of a solid texture at p.
inline float texture_weight(const Texture& t, const Vec3f& p) {
  const float inv = 1.0f / t.period;
  return 0.5f + (smooth_wave(p.x * inv) + smooth_wave(p.y * inv + 0.31f) + smooth_wave(p.z * inv + 0.67f)) *
                    (1.0f / 6.0f);
}

inline Rgb8 shade(const Texture& t, const Vec3f& p, const Vec3f& n, const Vec3f& light, float ambient) {
  const float w = texture_weight(t, p);
  // Hemisphere lighting: surfaces facing away from the light keep some contrast.
  const float l = ambient + (1.0f - ambient) * (0.5f + 0.5f * dot(n, light));
  auto channel = [&](uint8_t a, uint8_t b) {
    const float v = (static_cast<float>(a) + (static_cast<float>(b) - static_cast<float>(a)) * w) * l;
    return static_cast<uint8_t>(std::clamp(v + 0.5f, 0.0f, 255.0f));
  };
  return {channel(t.a.r, t.b.r), channel(t.a.g, t.b.g), channel(t.a.b, t.b.b)};
}

}  // namespace slamcast::dataset::geometry
