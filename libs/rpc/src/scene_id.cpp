#include "slamcast/rpc/scene_id.h"

#include <string>

#include "slamcast/core/error.h"

namespace slamcast::rpc {
namespace {

bool allowed(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
         c == '-';
}

}  // namespace

bool is_valid_scene_id(std::string_view id) {
  if (id.empty() || id.size() > kMaxSceneIdLength || id.front() == '.') return false;
  for (char c : id) {
    if (!allowed(c)) return false;
  }
  return true;
}

void require_valid_scene_id(std::string_view id) {
  if (is_valid_scene_id(id)) return;
  if (id.empty()) throw Error(ErrorCode::kInvalidArgument, "scene id is empty");
  if (id.size() > kMaxSceneIdLength) {
    throw Error(ErrorCode::kInvalidArgument,
                "scene id is longer than " + std::to_string(kMaxSceneIdLength) + " characters");
  }
  throw Error(ErrorCode::kInvalidArgument,
              "scene id must use only [A-Za-z0-9_.-] and must not start with '.'");
}

}  // namespace slamcast::rpc
