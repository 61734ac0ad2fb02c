#pragma once
// Scene ids name scenes in requests, tokens, metrics-free logs and data-directory paths, so they
// are restricted to a safe alphabet: 1 to 128 characters from [A-Za-z0-9_.-], not starting
// with '.'.

#include <string_view>

namespace slamcast::rpc {

inline constexpr std::size_t kMaxSceneIdLength = 128;

bool is_valid_scene_id(std::string_view id);

// Throws Error(kInvalidArgument) naming the problem when the id is not valid.
void require_valid_scene_id(std::string_view id);

}  // namespace slamcast::rpc
