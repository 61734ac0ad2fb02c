#pragma once
// The model server's checked conversions of slamcast.v1 messages: the shared ones of
// slamcast::proto_convert plus the viewer frustum; every failure is Error(kInvalidArgument)
// naming the field.

#include <string>

#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/model_server/frustum.h"
#include "slamcast/rpc/proto_convert.h"
#include "slamcast/v1/types.pb.h"

namespace slamcast::model_server {

using rpc::check_region;
using rpc::to_intrinsics;
using rpc::to_pose;

BlockFrustum to_frustum(const v1::ViewFrustum& view, float voxel_size);
// At most max_bytes bytes; Error(kInvalidArgument) naming `field` otherwise.
void check_length(const std::string& text, size_t max_bytes, const char* field);

}  // namespace slamcast::model_server
