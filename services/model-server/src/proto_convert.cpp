#include "proto_convert.h"

#include <cmath>

#include "slamcast/core/error.h"

namespace slamcast::model_server {
namespace {

[[noreturn]] void bad(const char* field, const std::string& why) {
  throw Error(ErrorCode::kInvalidArgument, std::string(field) + ": " + why);
}

bool finite(const v1::Vec3& v) { return std::isfinite(v.x()) && std::isfinite(v.y()) && std::isfinite(v.z()); }

}  // namespace

Pose to_pose(const v1::Pose& pose, const char* field) {
  if (pose.rotation_size() != 9) bad(field, "rotation needs exactly 9 values");
  Pose out;
  for (int i = 0; i < 9; ++i) {
    if (!std::isfinite(pose.rotation(i))) bad(field, "rotation is not finite");
    out.rotation.m[i] = pose.rotation(i);
  }
  // Orthonormal with determinant +1, within float noise of a renormalised client matrix.
  const Mat3f product = out.rotation * out.rotation.transposed();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      if (std::fabs(product(r, c) - (r == c ? 1.0f : 0.0f)) > 1e-3f) bad(field, "rotation is not orthonormal");
    }
  }
  const Mat3f& m = out.rotation;
  const float det = m(0, 0) * (m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1)) - m(0, 1) * (m(1, 0) * m(2, 2) - m(1, 2) * m(2, 0)) +
                    m(0, 2) * (m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0));
  if (det < 0) bad(field, "rotation is a reflection");
  if (!finite(pose.translation())) bad(field, "translation is not finite");
  out.translation = {pose.translation().x(), pose.translation().y(), pose.translation().z()};
  return out;
}

Intrinsics to_intrinsics(const v1::Intrinsics& intrinsics, const char* field) {
  Intrinsics out;
  if (intrinsics.width() == 0 || intrinsics.height() == 0 || intrinsics.width() > 65536 || intrinsics.height() > 65536) {
    bad(field, "width and height must be 1..65536");
  }
  out.width = static_cast<int32_t>(intrinsics.width());
  out.height = static_cast<int32_t>(intrinsics.height());
  out.fx = intrinsics.fx();
  out.fy = intrinsics.fy();
  out.cx = intrinsics.cx();
  out.cy = intrinsics.cy();
  if (!std::isfinite(out.fx) || !std::isfinite(out.fy) || !std::isfinite(out.cx) || !std::isfinite(out.cy) ||
      out.fx == 0 || out.fy == 0) {
    bad(field, "focal lengths must be finite and non-zero, principal point finite");
  }
  return out;
}

BlockFrustum to_frustum(const v1::ViewFrustum& view, float voxel_size) {
  if (!view.has_pose() || !view.has_intrinsics()) bad("view", "needs pose and intrinsics");
  return BlockFrustum(to_pose(view.pose(), "view.pose"), to_intrinsics(view.intrinsics(), "view.intrinsics"), view.near(),
                      view.far(), voxel_size);
}

void check_region(const v1::Region& region) {
  switch (region.shape_case()) {
    case v1::Region::kFrustum: {
      const auto& f = region.frustum();
      if (!f.has_pose() || !f.has_intrinsics()) bad("region.frustum", "needs pose and intrinsics");
      to_pose(f.pose(), "region.frustum.pose");
      to_intrinsics(f.intrinsics(), "region.frustum.intrinsics");
      if (!std::isfinite(f.near()) || !std::isfinite(f.far()) || f.near() < 0 || f.far() <= f.near()) {
        bad("region.frustum", "need 0 <= near < far");
      }
      return;
    }
    case v1::Region::kBox: {
      const auto& b = region.box();
      if (!finite(b.min()) || !finite(b.max())) bad("region.box", "corners must be finite");
      if (b.min().x() > b.max().x() || b.min().y() > b.max().y() || b.min().z() > b.max().z()) {
        bad("region.box", "min must not exceed max");
      }
      return;
    }
    default: bad("region", "needs a frustum or a box");
  }
}

void check_length(const std::string& text, size_t max_bytes, const char* field) {
  if (text.size() > max_bytes) bad(field, "longer than " + std::to_string(max_bytes) + " bytes");
}

}  // namespace slamcast::model_server
