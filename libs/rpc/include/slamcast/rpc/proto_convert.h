#pragma once
// Checked conversions between slamcast.v1 messages and core types, shared by every service and
// client (slamcast::proto_convert). Every failure is Error(kInvalidArgument) with a message
// "<field>: <why>", so a caller names the field as its peer spelled it ("frame.pose").

#include <cstdint>

#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/v1/types.pb.h"

namespace slamcast::rpc {

// Largest width or height of any image a message describes (capture frames, viewer views):
// 8K views fit, and a capture session's per-frame buffers stay bounded.
inline constexpr uint32_t kMaxImageSide = 8192;
// Largest deviation of R * R^T from the identity accepted as a rotation (float noise of a
// renormalised client matrix).
inline constexpr float kRotationTolerance = 1e-3f;

// Nine finite row-major values forming an orthonormal matrix with determinant +1, and a finite
// translation.
Pose to_pose(const v1::Pose& pose, const char* field);
// Width and height in 1..kMaxImageSide, finite non-zero focal lengths, finite principal point.
Intrinsics to_intrinsics(const v1::Intrinsics& intrinsics, const char* field);
// Finite coordinates.
Vec3f to_vec3(const v1::Vec3& v, const char* field);

void to_proto(const Pose& pose, v1::Pose& out);
void to_proto(const Intrinsics& intrinsics, v1::Intrinsics& out);
void to_proto(const Vec3f& v, v1::Vec3& out);

// A region of a reset: a frustum with valid pose and intrinsics and 0 <= near < far, or a box
// with finite corners and min <= max on every axis. `field` names the region ("region").
void check_region(const v1::Region& region, const char* field = "region");

}  // namespace slamcast::rpc
