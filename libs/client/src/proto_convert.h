#pragma once
// Core types <-> slamcast.v1 messages (the SDK's public headers are free of protobuf).

#include "slamcast/client/model_store.h"
#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/v1/types.pb.h"

namespace slamcast::client {

inline void to_proto(const Pose& pose, v1::Pose& out) {
  out.clear_rotation();
  for (float v : pose.rotation.m) out.add_rotation(v);
  out.mutable_translation()->set_x(pose.translation.x);
  out.mutable_translation()->set_y(pose.translation.y);
  out.mutable_translation()->set_z(pose.translation.z);
}

inline Pose from_proto(const v1::Pose& pose) {
  Pose out;
  if (pose.rotation_size() == 9) {
    for (int i = 0; i < 9; ++i) out.rotation.m[i] = pose.rotation(i);
  }
  out.translation = {pose.translation().x(), pose.translation().y(), pose.translation().z()};
  return out;
}

inline void to_proto(const Intrinsics& in, v1::Intrinsics& out) {
  out.set_width(static_cast<uint32_t>(in.width));
  out.set_height(static_cast<uint32_t>(in.height));
  out.set_fx(in.fx);
  out.set_fy(in.fy);
  out.set_cx(in.cx);
  out.set_cy(in.cy);
}

inline Intrinsics from_proto(const v1::Intrinsics& in) {
  return Intrinsics{static_cast<int32_t>(in.width()), static_cast<int32_t>(in.height()), in.fx(), in.fy(), in.cx(),
                    in.cy()};
}

inline void to_proto(const Vec3f& v, v1::Vec3& out) {
  out.set_x(v.x);
  out.set_y(v.y);
  out.set_z(v.z);
}

}  // namespace slamcast::client
