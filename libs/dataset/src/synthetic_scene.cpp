#include "slamcast/dataset/synthetic_scene.h"

#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <numbers>
#include <string>

#include "slamcast/core/error.h"
#include "synthetic_geometry.h"

namespace slamcast::dataset {
namespace {

using namespace geometry;

bool positive_finite(float v) { return v > 0.0f && std::isfinite(v); }

void check_texture(const Texture& t) {
  if (!positive_finite(t.period)) throw_error(ErrorCode::kInvalidArgument, "texture period must be positive");
}

// Cell-centred grid over [0, length): n >= 1 samples.
int grid_count(float length, float spacing) { return std::max(1, static_cast<int>(std::ceil(length / spacing))); }

}  // namespace

SyntheticScene::SyntheticScene(Vec3f room_min, Vec3f room_max) : room_min_(room_min), room_max_(room_max) {
  if (!(room_min.x < room_max.x && room_min.y < room_max.y && room_min.z < room_max.z)) {
    throw_error(ErrorCode::kInvalidArgument, "the room's minimum corner must lie below its maximum on every axis");
  }
  const Texture walls[kRoomSurfaces] = {
      {{214, 196, 160}, {150, 120, 90}, 0.7f},   // -x wall: sand
      {{170, 200, 220}, {90, 120, 160}, 0.6f},   // +x wall: blue
      {{210, 170, 170}, {140, 80, 90}, 0.8f},    // -y wall: rose
      {{180, 210, 170}, {90, 130, 80}, 0.65f},   // +y wall: green
      {{170, 120, 80}, {110, 70, 40}, 0.45f},    // floor: wood
      {{240, 240, 230}, {150, 150, 140}, 1.1f},  // ceiling: off-white
  };
  for (int i = 0; i < kRoomSurfaces; ++i) {
    refs_.push_back({Kind::kRoom, i});
    textures_.push_back(walls[i]);
  }
}

SyntheticScene SyntheticScene::default_room() {
  SyntheticScene s({-3.0f, -2.5f, 0.0f}, {3.0f, 2.5f, 2.8f});
  // Centre: a table-like block with a ball on it and a column beside it.
  s.add_box({{0.0f, 0.0f, 0.375f}, {0.55f, 0.35f, 0.375f}, 0.3f}, {{200, 60, 50}, {240, 200, 60}, 0.3f});
  s.add_sphere({{0.1f, 0.05f, 0.95f}, 0.2f}, {{40, 90, 200}, {230, 230, 240}, 0.15f});
  s.add_cylinder({{0.75f, -0.55f, 0.55f}, 0.16f, 0.55f}, {{60, 160, 80}, {220, 240, 120}, 0.2f});
  // Along the walls: a shelf, a low crate, a rotated box, a barrel, a floor ball
  // and a hanging ball.
  s.add_box({{2.7f, 0.8f, 0.9f}, {0.3f, 0.5f, 0.9f}, 0.0f}, {{120, 80, 160}, {230, 200, 240}, 0.35f});
  s.add_box({{-1.5f, -2.2f, 0.25f}, {0.5f, 0.3f, 0.25f}, 0.0f}, {{230, 140, 40}, {120, 60, 20}, 0.25f});
  s.add_box({{2.2f, -1.8f, 0.4f}, {0.35f, 0.3f, 0.4f}, 0.5f}, {{50, 170, 170}, {20, 70, 90}, 0.3f});
  s.add_cylinder({{-2.6f, -0.8f, 0.6f}, 0.25f, 0.6f}, {{170, 40, 40}, {250, 170, 150}, 0.25f});
  s.add_sphere({{1.0f, 2.1f, 0.25f}, 0.25f}, {{250, 220, 60}, {200, 90, 30}, 0.2f});
  s.add_sphere({{-1.9f, 1.7f, 1.7f}, 0.3f}, {{220, 90, 200}, {80, 30, 110}, 0.25f});
  return s;
}

int32_t SyntheticScene::add_box(const Box& box, const Texture& texture) {
  if (!positive_finite(box.half_size.x) || !positive_finite(box.half_size.y) || !positive_finite(box.half_size.z)) {
    throw_error(ErrorCode::kInvalidArgument, "box half sizes must be positive");
  }
  check_texture(texture);
  boxes_.push_back(box);
  refs_.push_back({Kind::kBox, static_cast<int32_t>(boxes_.size() - 1)});
  textures_.push_back(texture);
  box_surfaces_.push_back(surface_count() - 1);
  return surface_count() - 1;
}

int32_t SyntheticScene::add_sphere(const Sphere& sphere, const Texture& texture) {
  if (!positive_finite(sphere.radius)) throw_error(ErrorCode::kInvalidArgument, "sphere radius must be positive");
  check_texture(texture);
  spheres_.push_back(sphere);
  refs_.push_back({Kind::kSphere, static_cast<int32_t>(spheres_.size() - 1)});
  textures_.push_back(texture);
  sphere_surfaces_.push_back(surface_count() - 1);
  return surface_count() - 1;
}

int32_t SyntheticScene::add_cylinder(const Cylinder& cylinder, const Texture& texture) {
  if (!positive_finite(cylinder.radius) || !positive_finite(cylinder.half_height)) {
    throw_error(ErrorCode::kInvalidArgument, "cylinder radius and half height must be positive");
  }
  check_texture(texture);
  cylinders_.push_back(cylinder);
  refs_.push_back({Kind::kCylinder, static_cast<int32_t>(cylinders_.size() - 1)});
  textures_.push_back(texture);
  cylinder_surfaces_.push_back(surface_count() - 1);
  return surface_count() - 1;
}

void SyntheticScene::set_room_texture(int32_t face, const Texture& texture) {
  if (face < 0 || face >= kRoomSurfaces) throw_error(ErrorCode::kInvalidArgument, "room faces are 0-5");
  check_texture(texture);
  textures_[static_cast<size_t>(face)] = texture;
}

void SyntheticScene::set_light(Vec3f direction_to_light, float ambient) {
  if (norm(direction_to_light) == 0.0f || !(ambient >= 0.0f && ambient <= 1.0f)) {
    throw_error(ErrorCode::kInvalidArgument, "light needs a direction and an ambient term in [0, 1]");
  }
  light_ = normalized(direction_to_light);
  ambient_ = ambient;
}

void SyntheticScene::check_surface(int32_t surface) const {
  if (surface < 0 || surface >= surface_count()) {
    throw_error(ErrorCode::kOutOfRange, "surface " + std::to_string(surface) + " of " +
                                            std::to_string(surface_count()));
  }
}

float SyntheticScene::object_distance(int32_t surface, const Vec3f& p) const {
  const SurfaceRef r = refs_[static_cast<size_t>(surface)];
  switch (r.kind) {
    case Kind::kBox: return oriented_box_distance(boxes_[static_cast<size_t>(r.index)], p);
    case Kind::kSphere: return sphere_distance(spheres_[static_cast<size_t>(r.index)], p);
    case Kind::kCylinder: return cylinder_distance(cylinders_[static_cast<size_t>(r.index)], p);
    case Kind::kRoom: break;
  }
  return room_distance(room_min_, room_max_, p, nullptr);
}

SyntheticScene::Nearest SyntheticScene::nearest_surface(const Vec3f& p) const {
  Nearest best;
  int face = 0;
  best.distance = room_distance(room_min_, room_max_, p, &face);
  best.surface = face;
  for (int32_t s = kRoomSurfaces; s < surface_count(); ++s) {
    const float d = object_distance(s, p);
    if (d < best.distance) best = {d, s};
  }
  return best;
}

float SyntheticScene::signed_distance(const Vec3f& p) const { return nearest_surface(p).distance; }

Vec3f SyntheticScene::surface_normal(int32_t surface, const Vec3f& p) const {
  check_surface(surface);
  const SurfaceRef r = refs_[static_cast<size_t>(surface)];
  switch (r.kind) {
    case Kind::kRoom: return room_face_normal(r.index);
    case Kind::kBox: {
      const Box& b = boxes_[static_cast<size_t>(r.index)];
      const float c = std::cos(b.yaw), s = std::sin(b.yaw);
      return rotate_z(box_normal(rotate_z(p - b.center, c, -s), b.half_size), c, s);
    }
    case Kind::kSphere: {
      const Vec3f n = normalized(p - spheres_[static_cast<size_t>(r.index)].center);
      return norm(n) > 0 ? n : Vec3f{0, 0, 1};
    }
    case Kind::kCylinder: return cylinder_normal(cylinders_[static_cast<size_t>(r.index)], p);
  }
  return {0, 0, 1};
}

Rgb8 SyntheticScene::surface_color(int32_t surface, const Vec3f& p, const Vec3f& normal) const {
  check_surface(surface);
  return shade(textures_[static_cast<size_t>(surface)], p, normal, light_, ambient_);
}

Rgb8 SyntheticScene::color_at(const Vec3f& p) const {
  const int32_t s = nearest_surface(p).surface;
  return surface_color(s, p, surface_normal(s, p));
}

std::optional<RayHit> SyntheticScene::intersect(const Vec3f& o, const Vec3f& d, float t_min, float t_max) const {
  float t = t_max;
  int32_t surface = -1;
  Vec3f normal{};
  int face = -1;
  intersect_room(room_min_, room_max_, o, d, t, face);
  if (face >= 0 && t > t_min) {
    surface = face;
    normal = room_face_normal(face);
  } else {
    t = t_max;
  }
  for (size_t i = 0; i < boxes_.size(); ++i) {
    const Box& b = boxes_[i];
    const float c = std::cos(b.yaw), s = std::sin(b.yaw);
    const Vec3f lo = rotate_z(o - b.center, c, -s), ld = rotate_z(d, c, -s);
    int axis = 0;
    if (intersect_box_local(b.half_size, lo, ld, t_min, t, axis)) {
      surface = box_surfaces_[i];
      normal = box_entry_normal(axis, ld, c, s);
    }
  }
  for (size_t i = 0; i < spheres_.size(); ++i) {
    if (intersect_sphere(spheres_[i], o, d, t_min, t)) {
      surface = sphere_surfaces_[i];
      normal = normalized(o + d * t - spheres_[i].center);
    }
  }
  for (size_t i = 0; i < cylinders_.size(); ++i) {
    bool cap = false;
    if (intersect_cylinder(cylinders_[i], o, d, t_min, t, cap)) {
      surface = cylinder_surfaces_[i];
      normal = cylinder_normal(cylinders_[i], o + d * t);
    }
  }
  if (surface < 0) return std::nullopt;
  return RayHit{t, normal, surface};
}

SyntheticScene::BoundingSphere SyntheticScene::object_bounds(int32_t surface) const {
  check_surface(surface);
  const SurfaceRef r = refs_[static_cast<size_t>(surface)];
  switch (r.kind) {
    case Kind::kBox: {
      const Box& b = boxes_[static_cast<size_t>(r.index)];
      return {b.center, norm(b.half_size)};
    }
    case Kind::kSphere: {
      const Sphere& s = spheres_[static_cast<size_t>(r.index)];
      return {s.center, s.radius};
    }
    case Kind::kCylinder: {
      const Cylinder& c = cylinders_[static_cast<size_t>(r.index)];
      return {c.center, std::sqrt(c.radius * c.radius + c.half_height * c.half_height)};
    }
    case Kind::kRoom: break;
  }
  throw_error(ErrorCode::kInvalidArgument, "the room surfaces have no bounding sphere");
}

std::vector<SurfacePoint> SyntheticScene::sample_surface(float spacing) const {
  if (!positive_finite(spacing)) throw_error(ErrorCode::kInvalidArgument, "surface sample spacing must be positive");
  // A sample is visible when no other solid (room exterior included) contains it
  // or touches it: faces resting on the floor or against a wall are left out.
  constexpr float kContact = 1e-4f;
  std::vector<SurfacePoint> points;
  auto emit = [&](int32_t surface, const Vec3f& p, const Vec3f& n) {
    if (surface >= kRoomSurfaces && room_distance(room_min_, room_max_, p, nullptr) <= kContact) return;
    for (int32_t o = kRoomSurfaces; o < surface_count(); ++o) {
      if (o != surface && object_distance(o, p) <= kContact) return;
    }
    points.push_back({p, n, surface_color(surface, p, n)});
  };
  // A rectangle: corner + [0, a) * u + [0, b) * v, cell-centred samples.
  auto rectangle = [&](int32_t surface, const Vec3f& corner, const Vec3f& u, float a, const Vec3f& v, float b,
                       const Vec3f& n) {
    const int na = grid_count(a, spacing), nb = grid_count(b, spacing);
    for (int j = 0; j < nb; ++j) {
      for (int i = 0; i < na; ++i) {
        const float s = (static_cast<float>(i) + 0.5f) * a / static_cast<float>(na);
        const float t = (static_cast<float>(j) + 0.5f) * b / static_cast<float>(nb);
        emit(surface, corner + u * s + v * t, n);
      }
    }
  };

  const Vec3f lo = room_min_, hi = room_max_, size = hi - lo;
  const Vec3f ex{1, 0, 0}, ey{0, 1, 0}, ez{0, 0, 1};
  rectangle(0, lo, ey, size.y, ez, size.z, ex);
  rectangle(1, {hi.x, lo.y, lo.z}, ey, size.y, ez, size.z, -ex);
  rectangle(2, lo, ex, size.x, ez, size.z, ey);
  rectangle(3, {lo.x, hi.y, lo.z}, ex, size.x, ez, size.z, -ey);
  rectangle(4, lo, ex, size.x, ey, size.y, ez);
  rectangle(5, {lo.x, lo.y, hi.z}, ex, size.x, ey, size.y, -ez);

  for (size_t i = 0; i < boxes_.size(); ++i) {
    const Box& b = boxes_[i];
    const int32_t id = box_surfaces_[i];
    const float c = std::cos(b.yaw), s = std::sin(b.yaw);
    const Vec3f axes[3] = {rotate_z(ex, c, s), rotate_z(ey, c, s), ez};
    const float h[3] = {b.half_size.x, b.half_size.y, b.half_size.z};
    for (int axis = 0; axis < 3; ++axis) {
      const int ua = (axis + 1) % 3, va = (axis + 2) % 3;
      for (float sign : {-1.0f, 1.0f}) {
        const Vec3f n = axes[axis] * sign;
        const Vec3f corner = b.center + n * h[axis] - axes[ua] * h[ua] - axes[va] * h[va];
        rectangle(id, corner, axes[ua], 2 * h[ua], axes[va], 2 * h[va], n);
      }
    }
  }
  for (size_t i = 0; i < spheres_.size(); ++i) {
    // Fibonacci lattice: near-uniform points, one per spacing^2 of area.
    const Sphere& s = spheres_[i];
    const int n = std::max(8, static_cast<int>(std::ceil(4 * std::numbers::pi_v<float> * s.radius * s.radius /
                                                        (spacing * spacing))));
    const float golden = std::numbers::pi_v<float> * (3.0f - std::sqrt(5.0f));
    for (int k = 0; k < n; ++k) {
      const float z = 1.0f - 2.0f * (static_cast<float>(k) + 0.5f) / static_cast<float>(n);
      const float r = std::sqrt(std::max(0.0f, 1.0f - z * z));
      const float phi = golden * static_cast<float>(k);
      const Vec3f dir{r * std::cos(phi), r * std::sin(phi), z};
      emit(sphere_surfaces_[i], s.center + dir * s.radius, dir);
    }
  }
  for (size_t i = 0; i < cylinders_.size(); ++i) {
    const Cylinder& c = cylinders_[i];
    const int32_t id = cylinder_surfaces_[i];
    const int n_around = grid_count(2 * std::numbers::pi_v<float> * c.radius, spacing);
    const int n_up = grid_count(2 * c.half_height, spacing);
    for (int j = 0; j < n_up; ++j) {
      const float z = c.center.z - c.half_height + (static_cast<float>(j) + 0.5f) * 2 * c.half_height / n_up;
      for (int k = 0; k < n_around; ++k) {
        const float phi = 2 * std::numbers::pi_v<float> * (static_cast<float>(k) + 0.5f) / n_around;
        const Vec3f dir{std::cos(phi), std::sin(phi), 0};
        emit(id, Vec3f{c.center.x, c.center.y, z} + dir * c.radius, dir);
      }
    }
    // Caps: rings of equal spacing.
    const int rings = grid_count(c.radius, spacing);
    for (float sign : {-1.0f, 1.0f}) {
      for (int ring = 0; ring < rings; ++ring) {
        const float rho = (static_cast<float>(ring) + 0.5f) * c.radius / rings;
        const int n = grid_count(2 * std::numbers::pi_v<float> * rho, spacing);
        for (int k = 0; k < n; ++k) {
          const float phi = 2 * std::numbers::pi_v<float> * (static_cast<float>(k) + 0.5f) / n;
          emit(id, {c.center.x + rho * std::cos(phi), c.center.y + rho * std::sin(phi), c.center.z + sign * c.half_height},
               {0, 0, sign});
        }
      }
    }
  }
  return points;
}

void write_ply(const std::filesystem::path& file, std::span<const SurfacePoint> points) {
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw_error(ErrorCode::kInvalidArgument, "cannot write '" + file.string() + "'");
  out << "ply\nformat binary_little_endian 1.0\ncomment slamcast synthetic ground-truth surface\n"
      << "element vertex " << points.size() << "\n"
      << "property float x\nproperty float y\nproperty float z\n"
      << "property float nx\nproperty float ny\nproperty float nz\n"
      << "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  static_assert(std::endian::native == std::endian::little, "PLY output assumes a little-endian host");
  std::vector<char> buffer;
  constexpr size_t kRecord = 6 * sizeof(float) + 3;
  buffer.resize(points.size() * kRecord);
  char* w = buffer.data();
  for (const SurfacePoint& p : points) {
    const float f[6] = {p.position.x, p.position.y, p.position.z, p.normal.x, p.normal.y, p.normal.z};
    std::memcpy(w, f, sizeof f);
    w[24] = static_cast<char>(p.color.r);
    w[25] = static_cast<char>(p.color.g);
    w[26] = static_cast<char>(p.color.b);
    w += kRecord;
  }
  out.write(buffer.data(), static_cast<std::streamsize>(buffer.size()));
  if (!out) throw_error(ErrorCode::kInvalidArgument, "cannot write '" + file.string() + "'");
}

}  // namespace slamcast::dataset
