#pragma once
// TSDF integration of one voxel: project its centre, take the depth of the
// nearest pixel, and fold the projective signed distance (truncated, divided by
// the truncation) and the pixel colour into the weighted running averages.
// Voxels behind the band (sdf < -truncation) are occluded and left alone; voxels
// in front of it are free space and move towards +1.

#include "common/volume.h"

namespace slamcast::fusion::detail {

struct IntegrationInputs {
  DepthView depth;
  const Rgb8* color = nullptr;  // same size as depth, or nullptr
  Intrinsics intrinsics;
  Pose world_to_camera;
  VolumeParams volume;
};

SLAMCAST_HD SLAMCAST_FORCEINLINE uint8_t blend_channel(uint8_t old_value, float weight, uint8_t sample,
                                                      float inv_new_weight) {
  return static_cast<uint8_t>((static_cast<float>(old_value) * weight + static_cast<float>(sample)) * inv_new_weight +
                              0.5f);
}

// The pixel a voxel centre at camera-space point pc projects to and the
// projective signed distance of its depth; -1 when there is no usable
// measurement (behind the camera, outside the image, no depth, occluded).
// Branch-free (an out-of-view voxel reads pixel 0 and is masked), so that host
// loops over a row of voxels vectorise.
SLAMCAST_HD SLAMCAST_FORCEINLINE int voxel_measurement(Vec3f pc, const IntegrationInputs& in, float* sdf) {
  const Intrinsics& k = in.intrinsics;
  const float inv_z = 1.0f / pc.z;
  const float fu = k.fx * pc.x * inv_z + k.cx + 0.5f;
  const float fv = k.fy * pc.y * inv_z + k.cy + 0.5f;
  const float width = static_cast<float>(in.depth.width), height = static_cast<float>(in.depth.height);
  const bool inside = (pc.z > 0.0f) & (fu >= 0.0f) & (fv >= 0.0f) & (fu < width) & (fv < height);
  // Clamped (NaN to 0), the conversion is a floor and the read always in the image.
  const int u = static_cast<int>(min_f(max_f(fu, 0.0f), width - 1.0f));
  const int v = static_cast<int>(min_f(max_f(fv, 0.0f), height - 1.0f));
  const int pixel = v * in.depth.width + u;
  const float d = in.depth.data[pixel];
  const float s = d - pc.z;
  *sdf = s;
  return inside & (d > 0.0f) & (s >= -in.volume.truncation) ? pixel : -1;
}

// Folds a measurement into voxel v (colour: nullptr for none). Returns true
// when any byte of the voxel changed.
SLAMCAST_HD SLAMCAST_FORCEINLINE bool update_voxel(TsdfVoxel& v, float sdf, const Rgb8* color, const VolumeParams& vp) {
  const float tsdf = min_f(1.0f, sdf * vp.inv_truncation);
  const TsdfVoxel old = v;
  const float weight = old.weight;
  const float new_weight = weight + 1.0f;
  const float inv_new_weight = 1.0f / new_weight;
  TsdfVoxel nv = old;
  nv.tsdf = (old.tsdf * weight + tsdf) * inv_new_weight;
  nv.weight = min_f(new_weight, vp.max_weight);
  // Colour only near the surface: free space far in front shows other things.
  if (color && sdf < vp.truncation) {
    nv.r = blend_channel(old.r, weight, color->r, inv_new_weight);
    nv.g = blend_channel(old.g, weight, color->g, inv_new_weight);
    nv.b = blend_channel(old.b, weight, color->b, inv_new_weight);
  }
  const bool changed = !(nv == old);
  v = nv;
  return changed;
}

// One voxel, as a CUDA thread runs it.
SLAMCAST_HD SLAMCAST_FORCEINLINE bool integrate_voxel(TsdfVoxel& v, const Vec3f& pc, const IntegrationInputs& in) {
  float sdf;
  const int pixel = voxel_measurement(pc, in, &sdf);
  if (pixel < 0) return false;
  return update_voxel(v, sdf, in.color ? in.color + pixel : nullptr, in.volume);
}

}  // namespace slamcast::fusion::detail
