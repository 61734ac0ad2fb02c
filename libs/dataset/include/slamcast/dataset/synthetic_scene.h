#pragma once
// An analytic indoor scene with exact ground truth: the inside of a room
// (floor, ceiling, four walls) with boxes, spheres and capped cylinders, each
// surface with a procedural solid texture. World frame: z up, metres.
//
// Ground truth it answers exactly: the first surface along a ray (analytic
// intersections, no sphere tracing), the signed distance to the surface
// (positive in free space), the surface colour at a point, and a dense point
// sample of the visible surface with normals.
//
// The signed distance is min(room, objects) of exact primitive distances: exact
// for every point in free space, and inside a solid exact except near places
// where two solids touch or overlap (there it may under-estimate |d|).

#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <vector>

#include "slamcast/core/math.h"
#include "slamcast/core/voxel.h"

namespace slamcast::dataset {

// Solid texture: a smooth blend between two colours, periodic in x, y and z, so
// colour varies along every surface and fused colour can be checked anywhere.
struct Texture {
  Rgb8 a{200, 200, 200};
  Rgb8 b{80, 80, 80};
  float period = 0.5f;  // metres
};

struct Box {
  Vec3f center;
  Vec3f half_size;
  float yaw = 0.0f;  // rotation about the world z axis, radians
};

struct Sphere {
  Vec3f center;
  float radius = 0.0f;
};

// Axis along world z.
struct Cylinder {
  Vec3f center;  // middle of the axis
  float radius = 0.0f;
  float half_height = 0.0f;
};

struct RayHit {
  float t = 0.0f;   // ray parameter: point = origin + t * direction
  Vec3f normal;     // unit, pointing into free space
  int32_t surface = -1;
};

struct SurfacePoint {
  Vec3f position;
  Vec3f normal;  // unit, pointing into free space
  Rgb8 color;
};

class SyntheticScene {
 public:
  // Surfaces 0-5 are the room: -x, +x, -y, +y walls, floor, ceiling.
  static constexpr int32_t kRoomSurfaces = 6;

  // An empty room spanning [room_min, room_max]. Throws kInvalidArgument unless
  // room_min < room_max on every axis.
  SyntheticScene(Vec3f room_min, Vec3f room_max);

  // The standard test room (6 x 5 x 2.8 m, centred at x = y = 0, floor z = 0) with
  // three boxes, three spheres and two cylinders, clear of the default camera path.
  static SyntheticScene default_room();

  // Add an object; returns its surface id. Throws kInvalidArgument for
  // non-positive sizes.
  int32_t add_box(const Box& box, const Texture& texture);
  int32_t add_sphere(const Sphere& sphere, const Texture& texture);
  int32_t add_cylinder(const Cylinder& cylinder, const Texture& texture);
  void set_room_texture(int32_t face, const Texture& texture);

  // Light for the view-independent (hemisphere) shading of the colours.
  void set_light(Vec3f direction_to_light, float ambient);

  Vec3f room_min() const { return room_min_; }
  Vec3f room_max() const { return room_max_; }
  std::span<const Box> boxes() const { return boxes_; }
  std::span<const Sphere> spheres() const { return spheres_; }
  std::span<const Cylinder> cylinders() const { return cylinders_; }
  int32_t surface_count() const { return static_cast<int32_t>(textures_.size()); }
  const Texture& texture(int32_t surface) const {
    check_surface(surface);
    return textures_[static_cast<size_t>(surface)];
  }
  Vec3f light_direction() const { return light_; }
  float ambient() const { return ambient_; }

  // Exact signed distance (metres) to the scene surface, > 0 in free space.
  float signed_distance(const Vec3f& p) const;
  // Signed distance and id of the nearest surface.
  struct Nearest {
    float distance = 0.0f;
    int32_t surface = -1;
  };
  Nearest nearest_surface(const Vec3f& p) const;
  // Unit normal of surface `surface` at (or nearest to) p, pointing into free space.
  Vec3f surface_normal(int32_t surface, const Vec3f& p) const;

  // Shaded colour of surface `surface` at p with normal n (what the camera sees).
  Rgb8 surface_color(int32_t surface, const Vec3f& p, const Vec3f& normal) const;
  // Colour of the surface nearest to p (the ground truth for fused colour).
  Rgb8 color_at(const Vec3f& p) const;

  // First surface along origin + t * direction with t in (t_min, t_max]. The
  // direction need not be unit length. `origin` should be in free space.
  std::optional<RayHit> intersect(const Vec3f& origin, const Vec3f& direction, float t_min = 0.0f,
                                  float t_max = 1e30f) const;

  // Points on the visible surface (the boundary of free space) about `spacing`
  // apart, with normals and colours. Throws kInvalidArgument for spacing <= 0.
  std::vector<SurfacePoint> sample_surface(float spacing) const;

  // Bounding sphere of an object surface (for culling); the room has none.
  struct BoundingSphere {
    Vec3f center;
    float radius = 0.0f;
  };
  BoundingSphere object_bounds(int32_t surface) const;

  // What kind of primitive a surface id is and its index in boxes()/spheres()/cylinders().
  enum class Kind : uint8_t { kRoom, kBox, kSphere, kCylinder };
  struct SurfaceRef {
    Kind kind = Kind::kRoom;
    int32_t index = 0;
  };
  SurfaceRef surface_ref(int32_t surface) const { return refs_[static_cast<size_t>(surface)]; }

 private:
  float object_distance(int32_t surface, const Vec3f& p) const;
  void check_surface(int32_t surface) const;

  Vec3f room_min_, room_max_;
  std::vector<Box> boxes_;
  std::vector<Sphere> spheres_;
  std::vector<Cylinder> cylinders_;
  std::vector<int32_t> box_surfaces_, sphere_surfaces_, cylinder_surfaces_;  // surface id of each primitive
  std::vector<SurfaceRef> refs_;    // by surface id
  std::vector<Texture> textures_;   // by surface id
  Vec3f light_ = normalized(Vec3f{0.3f, 0.5f, 1.0f});
  float ambient_ = 0.35f;
};

// Binary little-endian PLY point cloud: x y z nx ny nz (float) red green blue (uchar).
void write_ply(const std::filesystem::path& file, std::span<const SurfacePoint> points);

}  // namespace slamcast::dataset
