#include "proto_convert.h"

#include "slamcast/core/error.h"

namespace slamcast::model_server {
namespace {

[[noreturn]] void bad(const char* field, const std::string& why) {
  throw Error(ErrorCode::kInvalidArgument, std::string(field) + ": " + why);
}

}  // namespace

BlockFrustum to_frustum(const v1::ViewFrustum& view, float voxel_size) {
  if (!view.has_pose() || !view.has_intrinsics()) bad("view", "needs pose and intrinsics");
  return BlockFrustum(to_pose(view.pose(), "view.pose"), to_intrinsics(view.intrinsics(), "view.intrinsics"), view.near(),
                      view.far(), voxel_size);
}

void check_length(const std::string& text, size_t max_bytes, const char* field) {
  if (text.size() > max_bytes) bad(field, "longer than " + std::to_string(max_bytes) + " bytes");
}

}  // namespace slamcast::model_server
