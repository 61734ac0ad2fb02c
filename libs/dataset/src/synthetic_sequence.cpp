#include "slamcast/dataset/synthetic_sequence.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

#include "slamcast/core/error.h"
#include "slamcast/core/hash.h"
#include "synthetic_geometry.h"

namespace slamcast::dataset {
namespace {

using namespace geometry;
using Kind = SyntheticScene::Kind;

constexpr int kTile = 16;  // pixels; objects are culled per tile

// An object with the per-view terms of its ray intersection precomputed.
struct ViewObject {
  Kind kind = Kind::kBox;
  int32_t surface = 0;
  int32_t index = 0;
  SyntheticScene::BoundingSphere bounds;
  // box: camera origin in the box frame, yaw rotation
  Vec3f local_origin;
  float cos_yaw = 1, sin_yaw = 0;
};

struct Hit {
  float t = 1e30f;
  int32_t surface = -1;
  Kind kind = Kind::kRoom;
  int32_t index = 0;  // room face or object index
  int axis = 0;       // box: entry axis
  bool cap = false;   // cylinder: hit on a cap
};

// A cone from the camera centre through one tile, for culling bounding spheres.
struct TileCone {
  Vec3f axis;  // unit, world
  float half_angle = 0;
};

bool sphere_in_cone(const TileCone& cone, const Vec3f& origin, const SyntheticScene::BoundingSphere& b) {
  constexpr float kMargin = 2e-3f;  // radians, covers the rounding of acos near 0
  const Vec3f v = b.center - origin;
  const float dist = norm(v);
  if (dist <= b.radius) return true;
  const float angle = std::acos(std::clamp(dot(v, cone.axis) / dist, -1.0f, 1.0f));
  return angle <= cone.half_angle + std::asin(b.radius / dist) + kMargin;
}

// Noise of one pixel from 64 hashed bits: a standard normal (Box-Muller on two
// 24-bit uniforms) and a 16-bit uniform for dropouts. Counter-based, so it does
// not depend on the order in which pixels are rendered.
struct PixelNoise {
  float normal;
  float uniform;
};

uint64_t frame_noise_key(uint64_t seed, uint64_t key) {
  const MixHash mix;
  return mix(mix(seed ^ 0x9e3779b97f4a7c15ull) ^ key);
}

PixelNoise pixel_noise(uint64_t frame_key, uint64_t pixel) {
  const uint64_t h = MixHash{}(frame_key ^ (pixel * 0xbf58476d1ce4e5b9ull));
  const float u1 = (static_cast<float>(h >> 40) + 0.5f) * (1.0f / 16777216.0f);
  const float u2 = static_cast<float>((h >> 16) & 0xffffff) * (1.0f / 16777216.0f);
  const float u3 = (static_cast<float>(h & 0xffff) + 0.5f) * (1.0f / 65536.0f);
  return {std::sqrt(-2.0f * std::log(u1)) * std::cos(2.0f * std::numbers::pi_v<float> * u2), u3};
}

}  // namespace

DepthNoise DepthNoise::kinect(uint64_t seed) {
  DepthNoise n;
  n.enabled = true;
  n.dropout_probability = 0.01f;
  n.seed = seed;
  return n;
}

SyntheticRenderer::SyntheticRenderer(const SyntheticScene& scene, const RenderOptions& options)
    : scene_(&scene), options_(options) {
  const Intrinsics& k = options.intrinsics;
  if (!k.valid()) throw_error(ErrorCode::kInvalidArgument, "synthetic camera intrinsics are not valid");
  const DepthNoise& n = options.noise;
  if (!(n.sigma_base >= 0) || !(n.sigma_quadratic >= 0) || n.disparity_steps < 0 || !(n.focal_baseline >= 0) ||
      !(n.dropout_probability >= 0 && n.dropout_probability <= 1) ||
      !(n.grazing_angle_deg > 0 && n.grazing_angle_deg <= 90)) {
    throw_error(ErrorCode::kInvalidArgument,
                "depth noise: sigmas and focal_baseline must be >= 0, disparity_steps >= 0, dropout_probability in "
                "[0, 1], grazing_angle_deg in (0, 90]");
  }
  if (!(options.min_depth >= 0) || !(options.max_depth >= options.min_depth)) {
    throw_error(ErrorCode::kInvalidArgument, "synthetic depth range must satisfy 0 <= min_depth <= max_depth");
  }
}

void SyntheticRenderer::render(const Pose& pose, uint64_t noise_key, Frame& frame, ThreadPool* pool,
                               RenderedSurface* truth) const {
  const SyntheticScene& scene = *scene_;
  const Intrinsics& k = options_.intrinsics;
  const DepthNoise& noise = options_.noise;
  const int w = k.width, h = k.height;
  frame.intrinsics = k;
  frame.depth.resize(w, h);
  if (options_.render_color) {
    frame.color.resize(w, h);
  } else {
    frame.color.resize(0, 0);
  }
  if (truth) {
    truth->surface.resize(w, h, -1);
    truth->normal.resize(w, h);
  }

  const Vec3f o = pose.translation;
  const Mat3f& r = pose.rotation;
  const Vec3f col0{r(0, 0), r(1, 0), r(2, 0)}, col1{r(0, 1), r(1, 1), r(2, 1)}, col2{r(0, 2), r(1, 2), r(2, 2)};
  // World ray of pixel (u, v) with camera-space z = 1, so that t is the depth.
  auto ray = [&](float u, float v) { return col0 * ((u - k.cx) / k.fx) + col1 * ((v - k.cy) / k.fy) + col2; };

  std::vector<ViewObject> objects;
  for (int32_t s = SyntheticScene::kRoomSurfaces; s < scene.surface_count(); ++s) {
    ViewObject vo;
    const auto ref = scene.surface_ref(s);
    vo.kind = ref.kind;
    vo.surface = s;
    vo.index = ref.index;
    vo.bounds = scene.object_bounds(s);
    if (ref.kind == Kind::kBox) {
      const Box& b = scene.boxes()[static_cast<size_t>(ref.index)];
      vo.cos_yaw = std::cos(b.yaw);
      vo.sin_yaw = std::sin(b.yaw);
      vo.local_origin = rotate_z(o - b.center, vo.cos_yaw, -vo.sin_yaw);
    }
    objects.push_back(vo);
  }

  const float cos_grazing = std::cos(noise.grazing_angle_deg * std::numbers::pi_v<float> / 180.0f);
  const float focal_baseline = noise.focal_baseline > 0 ? noise.focal_baseline : 0.075f * std::abs(k.fx);
  const float steps = static_cast<float>(noise.disparity_steps);
  const float focal_baseline_steps = focal_baseline * steps;
  const uint64_t frame_key = frame_noise_key(noise.seed, noise_key);
  std::vector<const Texture*> textures;
  for (int32_t s = 0; s < scene.surface_count(); ++s) textures.push_back(&scene.texture(s));
  const Vec3f light = scene.light_direction();
  const float ambient = scene.ambient();
  const Vec3f lo = scene.room_min(), hi = scene.room_max();
  const int tiles_x = (w + kTile - 1) / kTile, tiles_y = (h + kTile - 1) / kTile;

  auto render_tile_row = [&](size_t ty_begin, size_t ty_end) {
    std::vector<const ViewObject*> candidates;
    for (size_t ty = ty_begin; ty < ty_end; ++ty) {
      const int y0 = static_cast<int>(ty) * kTile, y1 = std::min(h, y0 + kTile);
      for (int tx = 0; tx < tiles_x; ++tx) {
        const int x0 = tx * kTile, x1 = std::min(w, x0 + kTile);
        // Cone through the tile: axis through its centre, opening to its corners
        // (pixel centres +- 0.5 so every ray of the tile lies inside).
        TileCone cone;
        cone.axis = normalized(ray(0.5f * static_cast<float>(x0 + x1 - 1), 0.5f * static_cast<float>(y0 + y1 - 1)));
        float cos_half = 1.0f;
        for (float cu : {static_cast<float>(x0) - 0.5f, static_cast<float>(x1) - 0.5f}) {
          for (float cv : {static_cast<float>(y0) - 0.5f, static_cast<float>(y1) - 0.5f}) {
            cos_half = std::min(cos_half, dot(normalized(ray(cu, cv)), cone.axis));
          }
        }
        cone.half_angle = std::acos(std::clamp(cos_half, -1.0f, 1.0f));
        candidates.clear();
        for (const ViewObject& vo : objects) {
          if (sphere_in_cone(cone, o, vo.bounds)) candidates.push_back(&vo);
        }

        for (int y = y0; y < y1; ++y) {
          float* depth_row = frame.depth.row(y);
          Rgb8* color_row = options_.render_color ? frame.color.row(y) : nullptr;
          for (int x = x0; x < x1; ++x) {
            const Vec3f d = ray(static_cast<float>(x), static_cast<float>(y));
            Hit hit;
            int face = -1;
            intersect_room(lo, hi, o, d, hit.t, face);
            hit.surface = face;
            hit.index = face;
            for (const ViewObject* vo : candidates) {
              switch (vo->kind) {
                case Kind::kBox: {
                  const Vec3f ld = rotate_z(d, vo->cos_yaw, -vo->sin_yaw);
                  int axis = 0;
                  if (intersect_box_local(scene.boxes()[static_cast<size_t>(vo->index)].half_size, vo->local_origin,
                                          ld, 0.0f, hit.t, axis)) {
                    hit.surface = vo->surface;
                    hit.kind = Kind::kBox;
                    hit.index = vo->index;
                    hit.axis = axis;
                  }
                  break;
                }
                case Kind::kSphere:
                  if (intersect_sphere(scene.spheres()[static_cast<size_t>(vo->index)], o, d, 0.0f, hit.t)) {
                    hit.surface = vo->surface;
                    hit.kind = Kind::kSphere;
                    hit.index = vo->index;
                  }
                  break;
                case Kind::kCylinder: {
                  bool cap = false;
                  if (intersect_cylinder(scene.cylinders()[static_cast<size_t>(vo->index)], o, d, 0.0f, hit.t, cap)) {
                    hit.surface = vo->surface;
                    hit.kind = Kind::kCylinder;
                    hit.index = vo->index;
                    hit.cap = cap;
                  }
                  break;
                }
                case Kind::kRoom: break;
              }
            }
            if (hit.surface < 0) {  // the camera is outside the room, looking away from it
              depth_row[x] = 0.0f;
              if (color_row) color_row[x] = {};
              continue;
            }
            const Vec3f p = o + d * hit.t;
            Vec3f n;
            switch (hit.kind) {
              case Kind::kRoom: n = room_face_normal(hit.index); break;
              case Kind::kBox: {
                const Box& b = scene.boxes()[static_cast<size_t>(hit.index)];
                const float c = std::cos(b.yaw), s = std::sin(b.yaw);
                n = box_entry_normal(hit.axis, rotate_z(d, c, -s), c, s);
                break;
              }
              case Kind::kSphere: n = normalized(p - scene.spheres()[static_cast<size_t>(hit.index)].center); break;
              case Kind::kCylinder: {
                const Cylinder& cy = scene.cylinders()[static_cast<size_t>(hit.index)];
                n = hit.cap ? Vec3f{0, 0, p.z > cy.center.z ? 1.0f : -1.0f}
                            : normalized(Vec3f{p.x - cy.center.x, p.y - cy.center.y, 0});
                break;
              }
            }
            if (color_row) color_row[x] = shade(*textures[static_cast<size_t>(hit.surface)], p, n, light, ambient);
            if (truth) {
              truth->surface(x, y) = hit.surface;
              truth->normal(x, y) = n;
            }

            float z = hit.t;
            if (noise.enabled) {
              const uint64_t pixel = static_cast<uint64_t>(y) * static_cast<uint64_t>(w) + static_cast<uint64_t>(x);
              const PixelNoise random = pixel_noise(frame_key, pixel);
              const float cos_view = -dot(n, d) / norm(d);
              if (cos_view < cos_grazing || random.uniform < noise.dropout_probability) {
                z = 0.0f;
              } else {
                z += noise.sigma(z) * random.normal;
                if (steps > 0 && z > 1e-6f) {
                  // Disparity in 1/steps pixels, rounded (positive, so truncating x + 0.5 rounds).
                  const float disparity_steps =
                      static_cast<float>(static_cast<int64_t>(focal_baseline_steps / z + 0.5f));
                  z = disparity_steps > 0 ? focal_baseline_steps / disparity_steps : 0.0f;
                }
              }
            }
            depth_row[x] = (z > 0 && z >= options_.min_depth && z <= options_.max_depth) ? z : 0.0f;
          }
        }
      }
    }
  };
  if (pool && pool->concurrency() > 1) {
    pool->parallel_for(0, static_cast<size_t>(tiles_y), 1, render_tile_row);
  } else {
    render_tile_row(0, static_cast<size_t>(tiles_y));
  }
}

Pose CameraPath::pose_at(double t) const {
  const double mean_radius = 0.5 * (static_cast<double>(radius_x) + radius_y);
  const double theta = start_angle + speed * t / mean_radius;
  const Vec3f eye{center.x + radius_x * static_cast<float>(std::cos(theta)),
                  center.y + radius_y * static_cast<float>(std::sin(theta)),
                  center.z + height_amplitude * static_cast<float>(std::sin(2.0 * theta))};
  const double look = theta + look_lead;
  const Vec3f target{center.x + look_radius * static_cast<float>(std::cos(look)),
                     center.y + look_radius * static_cast<float>(std::sin(look)),
                     center.z + look_height + 0.5f * height_amplitude * static_cast<float>(std::sin(theta))};
  const Vec3f forward = normalized(target - eye);
  const Vec3f right = normalized(cross(forward, Vec3f{0, 0, 1}));
  const Vec3f down = cross(forward, right);
  Pose p;
  p.rotation = Mat3f{{right.x, down.x, forward.x, right.y, down.y, forward.y, right.z, down.z, forward.z}};
  p.translation = eye;
  return p;
}

SyntheticSequence::SyntheticSequence(const SyntheticOptions& options, SyntheticScene scene)
    : options_(options), scene_(std::move(scene)), renderer_(scene_, options.render) {
  if (options.frames == 0) throw_error(ErrorCode::kInvalidArgument, "a synthetic sequence needs at least one frame");
  if (!(options.fps > 0) || !std::isfinite(options.fps)) {
    throw_error(ErrorCode::kInvalidArgument, "synthetic sequence fps must be positive");
  }
  const CameraPath& path = options.path;
  if (!(path.radius_x > 0) || !(path.radius_y > 0) || !(path.speed >= 0)) {
    throw_error(ErrorCode::kInvalidArgument, "camera path radii must be positive and its speed >= 0");
  }
  constexpr float kClearance = 0.05f;
  for (size_t i = 0; i < options.frames; ++i) {
    const Pose p = pose(i);
    const float d = scene_.signed_distance(p.translation);
    if (d < kClearance) {
      throw_error(ErrorCode::kInvalidArgument, "the camera path comes within " + std::to_string(d) +
                                                   " m of a surface at frame " + std::to_string(i));
    }
  }
}

double SyntheticSequence::timestamp(size_t i) const { return options_.start_time + static_cast<double>(i) / options_.fps; }

Pose SyntheticSequence::pose(size_t i) const {
  return options_.path.pose_at(static_cast<double>(i) / options_.fps);
}

std::vector<TimedPose> SyntheticSequence::trajectory() const {
  std::vector<TimedPose> poses(size());
  for (size_t i = 0; i < size(); ++i) poses[i] = {timestamp(i), pose(i)};
  return poses;
}

Frame SyntheticSequence::render(size_t i, ThreadPool* pool) const {
  Frame f;
  render_into(i, f, pool);
  return f;
}

void SyntheticSequence::render_into(size_t i, Frame& frame, ThreadPool* pool) const {
  if (i >= size()) {
    throw_error(ErrorCode::kOutOfRange, "synthetic frame " + std::to_string(i) + " of " + std::to_string(size()));
  }
  frame.index = static_cast<int64_t>(i);
  frame.timestamp = timestamp(i);
  frame.ground_truth = pose(i);
  renderer_.render(*frame.ground_truth, i, frame, pool);
}

}  // namespace slamcast::dataset
