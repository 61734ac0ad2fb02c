#pragma once
// A small CPU renderer for pictures of the local model (no GPU, no GL): a z-buffer rasterizer
// of the MC mesh with vertex colours and headlight shading, plus camera frusta drawn as
// depth-tested lines (peers: the capture camera, other viewers).
//
// Cameras follow slamcast's conventions (camera-to-world poses; camera x right, y down, z
// forward; pixel (0, 0) is the centre of the top-left pixel). Triangles with a vertex closer
// than `near` are skipped (MC triangles are a voxel small, so nothing visible is lost).

#include <span>

#include "slamcast/client/model_store.h"
#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/core/voxel.h"
#include "slamcast/dataset/image.h"
#include "slamcast/mc/mesh.h"

namespace slamcast::client {

using RgbImage = dataset::ColorImage;

struct FrustumMarker {
  Pose pose;             // camera-to-world
  Intrinsics intrinsics;
  float depth = 0.3f;    // metres from the centre to the drawn image plane
  Rgb8 colour{230, 40, 40};
};

struct RenderOptions {
  Rgb8 background{24, 24, 28};
  float near = 0.01f;
  float far = 1000.0f;
  // Skip triangles seen from behind (from inside the solid): walls between an outside camera
  // and a scanned room vanish, so overviews look into the room. MC triangles are
  // counter-clockwise seen from free space.
  bool cull_back_faces = false;
};

// Renders mesh and frusta as seen by the camera. kInvalidArgument for invalid intrinsics.
RgbImage render(const mc::Mesh& mesh, const Pose& camera_to_world, const Intrinsics& camera,
                std::span<const FrustumMarker> frusta = {}, const RenderOptions& options = {});

// A camera at `eye` looking at `target`; `up` is the world's up direction (for TUM / 7-Scenes
// data the first camera's -y). kInvalidArgument when eye == target or up is along the view.
Pose look_at(const Vec3f& eye, const Vec3f& target, const Vec3f& up);

// A pose that shows all of `box` from above and in front (along +z, looking down towards +y,
// the capture's first view direction), for intrinsics `camera`.
Pose overview_pose(const Box& box, const Intrinsics& camera);

// Pinhole intrinsics of a width x height image with the given horizontal field of view.
Intrinsics intrinsics_for(int width, int height, float horizontal_fov_degrees = 60.0f);

}  // namespace slamcast::client
