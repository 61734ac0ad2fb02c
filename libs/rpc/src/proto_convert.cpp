#include "slamcast/rpc/proto_convert.h"

#include <cmath>
#include <string>

#include "slamcast/core/error.h"

namespace slamcast::rpc {
namespace {

[[noreturn]] void bad(const std::string& field, const std::string& why) {
  throw Error(ErrorCode::kInvalidArgument, field + ": " + why);
}

bool finite(const v1::Vec3& v) { return std::isfinite(v.x()) && std::isfinite(v.y()) && std::isfinite(v.z()); }

float determinant(const Mat3f& m) {
  return m(0, 0) * (m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1)) - m(0, 1) * (m(1, 0) * m(2, 2) - m(1, 2) * m(2, 0)) +
         m(0, 2) * (m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0));
}

}  // namespace

Pose to_pose(const v1::Pose& pose, const char* field) {
  if (pose.rotation_size() != 9) bad(field, "rotation needs exactly 9 values, got " + std::to_string(pose.rotation_size()));
  Pose out;
  for (int i = 0; i < 9; ++i) {
    if (!std::isfinite(pose.rotation(i))) bad(field, "rotation is not finite");
    out.rotation.m[i] = pose.rotation(i);
  }
  const Mat3f product = out.rotation * out.rotation.transposed();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      if (std::fabs(product(r, c) - (r == c ? 1.0f : 0.0f)) > kRotationTolerance) {
        bad(field, "rotation is not orthonormal");
      }
    }
  }
  if (determinant(out.rotation) < 0) bad(field, "rotation is a reflection (determinant -1)");
  if (!finite(pose.translation())) bad(field, "translation is not finite");
  out.translation = {pose.translation().x(), pose.translation().y(), pose.translation().z()};
  return out;
}

Intrinsics to_intrinsics(const v1::Intrinsics& intrinsics, const char* field) {
  if (intrinsics.width() == 0 || intrinsics.height() == 0 || intrinsics.width() > kMaxImageSide ||
      intrinsics.height() > kMaxImageSide) {
    bad(field, "width and height must be 1.." + std::to_string(kMaxImageSide) + ", got " +
                   std::to_string(intrinsics.width()) + "x" + std::to_string(intrinsics.height()));
  }
  Intrinsics out{static_cast<int32_t>(intrinsics.width()), static_cast<int32_t>(intrinsics.height()), intrinsics.fx(),
                 intrinsics.fy(), intrinsics.cx(), intrinsics.cy()};
  if (!std::isfinite(out.fx) || !std::isfinite(out.fy) || !std::isfinite(out.cx) || !std::isfinite(out.cy) ||
      out.fx == 0 || out.fy == 0) {
    bad(field, "focal lengths must be finite and non-zero, the principal point finite");
  }
  return out;
}

Vec3f to_vec3(const v1::Vec3& v, const char* field) {
  if (!finite(v)) bad(field, "coordinates must be finite");
  return {v.x(), v.y(), v.z()};
}

void to_proto(const Pose& pose, v1::Pose& out) {
  out.clear_rotation();
  for (float value : pose.rotation.m) out.add_rotation(value);
  to_proto(pose.translation, *out.mutable_translation());
}

void to_proto(const Intrinsics& intrinsics, v1::Intrinsics& out) {
  out.set_width(static_cast<uint32_t>(intrinsics.width));
  out.set_height(static_cast<uint32_t>(intrinsics.height));
  out.set_fx(intrinsics.fx);
  out.set_fy(intrinsics.fy);
  out.set_cx(intrinsics.cx);
  out.set_cy(intrinsics.cy);
}

void to_proto(const Vec3f& v, v1::Vec3& out) {
  out.set_x(v.x);
  out.set_y(v.y);
  out.set_z(v.z);
}

void check_region(const v1::Region& region, const char* field) {
  const std::string name(field);
  switch (region.shape_case()) {
    case v1::Region::kFrustum: {
      const auto& f = region.frustum();
      if (!f.has_pose() || !f.has_intrinsics()) bad(name + ".frustum", "needs pose and intrinsics");
      to_pose(f.pose(), (name + ".frustum.pose").c_str());
      to_intrinsics(f.intrinsics(), (name + ".frustum.intrinsics").c_str());
      if (!std::isfinite(f.near()) || !std::isfinite(f.far()) || f.near() < 0 || f.far() <= f.near()) {
        bad(name + ".frustum", "need 0 <= near < far");
      }
      return;
    }
    case v1::Region::kBox: {
      const auto& b = region.box();
      if (!finite(b.min()) || !finite(b.max())) bad(name + ".box", "corners must be finite");
      if (b.min().x() > b.max().x() || b.min().y() > b.max().y() || b.min().z() > b.max().z()) {
        bad(name + ".box", "min must not exceed max");
      }
      return;
    }
    default: bad(name, "needs a frustum or a box");
  }
}

}  // namespace slamcast::rpc
