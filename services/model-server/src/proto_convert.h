#pragma once
// Checked conversions between slamcast.v1 messages and core types; every failure is
// Error(kInvalidArgument) naming the field.

#include <string>

#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/model_server/frustum.h"
#include "slamcast/v1/types.pb.h"

namespace slamcast::model_server {

Pose to_pose(const v1::Pose& pose, const char* field);
Intrinsics to_intrinsics(const v1::Intrinsics& intrinsics, const char* field);
BlockFrustum to_frustum(const v1::ViewFrustum& view, float voxel_size);
// Checks a region for a reset request (frustum or box with finite values, min <= max).
void check_region(const v1::Region& region);
// At most max_bytes bytes; Error(kInvalidArgument) naming `field` otherwise.
void check_length(const std::string& text, size_t max_bytes, const char* field);

}  // namespace slamcast::model_server
