#include "slamcast/client/render.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "slamcast/core/error.h"

namespace slamcast::client {
namespace {

struct ZBuffer {
  int width, height;
  std::vector<float> depth;  // camera z; +inf where nothing was drawn
  ZBuffer(int w, int h) : width(w), height(h), depth(static_cast<size_t>(w) * h, std::numeric_limits<float>::infinity()) {}
  float& at(int x, int y) { return depth[static_cast<size_t>(y) * width + x]; }
};

uint8_t to_byte(float v) { return static_cast<uint8_t>(std::clamp(v, 0.0f, 255.0f) + 0.5f); }

void draw_line(RgbImage& image, ZBuffer& z, const Pose& world_to_camera, const Intrinsics& k, Vec3f a, Vec3f b,
               Rgb8 colour, const RenderOptions& options) {
  Vec3f pa = world_to_camera * a, pb = world_to_camera * b;
  // Clip to z >= near.
  if (pa.z < options.near && pb.z < options.near) return;
  if (pa.z < options.near) pa = pa + (pb - pa) * ((options.near - pa.z) / (pb.z - pa.z));
  if (pb.z < options.near) pb = pb + (pa - pb) * ((options.near - pb.z) / (pa.z - pb.z));
  const Vec2f ua = k.project(pa), ub = k.project(pb);
  const float du = ub.x - ua.x, dv = ub.y - ua.y;
  const int steps = std::max(1, static_cast<int>(std::ceil(std::max(std::fabs(du), std::fabs(dv)))));
  if (steps > 100000) return;  // an endpoint projects absurdly far away
  const float inv_a = 1.0f / pa.z, inv_b = 1.0f / pb.z;
  for (int i = 0; i <= steps; ++i) {
    const float t = static_cast<float>(i) / static_cast<float>(steps);
    const int x = static_cast<int>(std::lround(ua.x + du * t));
    const int y = static_cast<int>(std::lround(ua.y + dv * t));
    const float depth = 1.0f / (inv_a + (inv_b - inv_a) * t);
    // Two pixels wide, so that frusta stay visible in small pictures.
    for (int dx = 0; dx <= 1; ++dx) {
      const int px = x + dx;
      if (px < 0 || y < 0 || px >= image.width() || y >= image.height()) continue;
      float& stored = z.at(px, y);
      if (depth <= stored * 1.001f) {
        stored = depth;
        image(px, y) = colour;
      }
    }
  }
}

}  // namespace

RgbImage render(const mc::Mesh& mesh, const Pose& camera_to_world, const Intrinsics& k,
                std::span<const FrustumMarker> frusta, const RenderOptions& options) {
  require(k.valid(), ErrorCode::kInvalidArgument, "render: invalid intrinsics");
  require(k.width <= 16384 && k.height <= 16384, ErrorCode::kInvalidArgument, "render: image larger than 16384 pixels");
  RgbImage image(k.width, k.height, options.background);
  ZBuffer z(k.width, k.height);
  const Pose world_to_camera = camera_to_world.inverse();

  std::vector<Vec3f> camera_points(mesh.positions.size());
  for (size_t i = 0; i < mesh.positions.size(); ++i) camera_points[i] = world_to_camera * mesh.positions[i];

  for (size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
    const uint32_t ia = mesh.indices[t], ib = mesh.indices[t + 1], ic = mesh.indices[t + 2];
    const Vec3f& a = camera_points[ia];
    const Vec3f& b = camera_points[ib];
    const Vec3f& c = camera_points[ic];
    if (a.z < options.near || b.z < options.near || c.z < options.near) continue;
    if (a.z > options.far && b.z > options.far && c.z > options.far) continue;
    // Counter-clockwise seen from free space: the normal points to the side the surface faces.
    if (options.cull_back_faces && dot(cross(b - a, c - a), a) >= 0.0f) continue;
    const Vec2f pa = k.project(a), pb = k.project(b), pc = k.project(c);
    const float area = (pb.x - pa.x) * (pc.y - pa.y) - (pb.y - pa.y) * (pc.x - pa.x);
    if (std::fabs(area) < 1e-12f) continue;
    const int x0 = std::max(0, static_cast<int>(std::ceil(std::min({pa.x, pb.x, pc.x}))));
    const int x1 = std::min(k.width - 1, static_cast<int>(std::floor(std::max({pa.x, pb.x, pc.x}))));
    const int y0 = std::max(0, static_cast<int>(std::ceil(std::min({pa.y, pb.y, pc.y}))));
    const int y1 = std::min(k.height - 1, static_cast<int>(std::floor(std::max({pa.y, pb.y, pc.y}))));
    if (x0 > x1 || y0 > y1) continue;
    // Headlight shading by the face normal, both sides lit.
    const Vec3f n = normalized(cross(b - a, c - a));
    const Vec3f centre = normalized(a + b + c);
    const float shade = 0.3f + 0.7f * std::fabs(dot(n, centre));
    const Rgb8 ca = mesh.colours[ia], cb = mesh.colours[ib], cc = mesh.colours[ic];
    const float inv_area = 1.0f / area;
    const float iza = 1.0f / a.z, izb = 1.0f / b.z, izc = 1.0f / c.z;
    for (int y = y0; y <= y1; ++y) {
      const float fy = static_cast<float>(y);
      for (int x = x0; x <= x1; ++x) {
        const float fx = static_cast<float>(x);
        const float w0 = ((pb.x - fx) * (pc.y - fy) - (pb.y - fy) * (pc.x - fx)) * inv_area;
        const float w1 = ((pc.x - fx) * (pa.y - fy) - (pc.y - fy) * (pa.x - fx)) * inv_area;
        const float w2 = 1.0f - w0 - w1;
        if (w0 < 0.0f || w1 < 0.0f || w2 < 0.0f) continue;
        const float depth = 1.0f / (w0 * iza + w1 * izb + w2 * izc);
        float& stored = z.at(x, y);
        if (depth >= stored) continue;
        stored = depth;
        image(x, y) = Rgb8{to_byte((w0 * ca.r + w1 * cb.r + w2 * cc.r) * shade),
                           to_byte((w0 * ca.g + w1 * cb.g + w2 * cc.g) * shade),
                           to_byte((w0 * ca.b + w1 * cb.b + w2 * cc.b) * shade)};
      }
    }
  }

  for (const FrustumMarker& f : frusta) {
    if (!f.intrinsics.valid() || f.depth <= 0) continue;
    const float w = static_cast<float>(f.intrinsics.width - 1), h = static_cast<float>(f.intrinsics.height - 1);
    const std::array<Vec3f, 4> corners = {
        f.pose * f.intrinsics.unproject(0, 0, f.depth), f.pose * f.intrinsics.unproject(w, 0, f.depth),
        f.pose * f.intrinsics.unproject(w, h, f.depth), f.pose * f.intrinsics.unproject(0, h, f.depth)};
    for (int i = 0; i < 4; ++i) {
      draw_line(image, z, world_to_camera, k, f.pose.translation, corners[i], f.colour, options);
      draw_line(image, z, world_to_camera, k, corners[i], corners[(i + 1) % 4], f.colour, options);
    }
  }
  return image;
}

Pose look_at(const Vec3f& eye, const Vec3f& target, const Vec3f& up) {
  const Vec3f forward = normalized(target - eye);
  require(norm(forward) > 0.0f, ErrorCode::kInvalidArgument, "look_at: eye and target coincide");
  const Vec3f right = normalized(cross(-up, forward));
  require(norm(right) > 0.0f, ErrorCode::kInvalidArgument, "look_at: up is parallel to the view direction");
  const Vec3f down = cross(forward, right);
  Pose pose;
  // Columns: the camera axes in world coordinates.
  pose.rotation = Mat3f{{right.x, down.x, forward.x, right.y, down.y, forward.y, right.z, down.z, forward.z}};
  pose.translation = eye;
  return pose;
}

Pose overview_pose(const Box& box, const Intrinsics& camera) {
  require(camera.valid(), ErrorCode::kInvalidArgument, "overview_pose: invalid intrinsics");
  const Vec3f centre = (box.min + box.max) * 0.5f;
  const float radius = std::max(0.05f, norm(box.max - box.min) * 0.5f);
  const float half_fov = std::min(std::atan2(0.5f * static_cast<float>(camera.width), std::fabs(camera.fx)),
                                  std::atan2(0.5f * static_cast<float>(camera.height), std::fabs(camera.fy)));
  const float distance = radius / std::sin(half_fov) * 1.05f;
  const Vec3f view = normalized(Vec3f{0.35f, 0.6f, 1.0f});
  return look_at(centre - view * distance, centre, Vec3f{0, -1, 0});
}

Intrinsics intrinsics_for(int width, int height, float horizontal_fov_degrees) {
  require(width > 0 && height > 0, ErrorCode::kInvalidArgument, "intrinsics_for: empty image");
  require(horizontal_fov_degrees > 1 && horizontal_fov_degrees < 179, ErrorCode::kInvalidArgument,
          "intrinsics_for: field of view must lie in (1, 179) degrees");
  const float f = 0.5f * static_cast<float>(width) / std::tan(horizontal_fov_degrees * 3.14159265f / 360.0f);
  return Intrinsics{width, height, f, f, 0.5f * static_cast<float>(width - 1), 0.5f * static_cast<float>(height - 1)};
}

}  // namespace slamcast::client
