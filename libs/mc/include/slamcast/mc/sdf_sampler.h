#pragma once
// Synthetic TSDF blocks from an analytic signed distance field (spheres, boxes, planes), the
// block source of the mc/codec tests and benchmarks where no fused model is at hand.
//
// Sampling mimics what projective fusion leaves behind: blocks are allocated within the
// truncation band of the surface, voxels in front of the surface and within the band are
// observed (tsdf = distance / truncation clamped to [-1, 1], an integer weight), voxels deeper
// than the band behind the surface stay unobserved, and voxels within the band carry the colour
// of the nearest primitive: its base colour with a smooth shading, a checker texture and
// per-voxel noise, so colour statistics are not trivially flat.

#include <cstdint>
#include <unordered_map>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/math.h"
#include "slamcast/core/voxel.h"

namespace slamcast::mc {

using TsdfBlockMap = std::unordered_map<BlockKey, TsdfBlock>;

class SdfScene {
 public:
  void add_sphere(Vec3f centre, float radius, Rgb8 colour);
  void add_box(Vec3f centre, Vec3f half_extents, Rgb8 colour);
  // The half-space dot(normal, p) < offset is solid; normal need not be unit length.
  void add_plane(Vec3f normal, float offset, Rgb8 colour);

  // Signed distance to the union of the solids (positive in free space; exact outside, a
  // bound inside) and, when colour is given, the base colour of the nearest primitive.
  float distance(Vec3f p, Rgb8* colour = nullptr) const;

  bool empty() const { return primitives_.empty(); }

  // A room corner of about 3 x 3 x 2.5 m with a table and objects on it, the size of a
  // 7-Scenes capture; bounds in room_min()/room_max().
  static SdfScene room();
  static Vec3f room_min() { return {-0.05f, -0.05f, -0.05f}; }
  static Vec3f room_max() { return {3.0f, 3.0f, 2.5f}; }

 private:
  enum class Kind { kSphere, kBox, kPlane };
  struct Primitive {
    Kind kind;
    Vec3f a;  // centre (sphere, box) or unit normal (plane)
    Vec3f b;  // half extents (box); b.x radius (sphere); b.x offset (plane)
    Rgb8 colour;
  };
  std::vector<Primitive> primitives_;
};

struct SdfSampling {
  float voxel_size = 0.005f;
  float truncation = 0.02f;
  Vec3f min{-0.5f, -0.5f, -0.5f};  // sampled region (world units)
  Vec3f max{0.5f, 0.5f, 0.5f};
  int colour_noise = 6;      // per-voxel colour noise amplitude (+-)
  float tsdf_noise = 0.02f;  // noise on tsdf values, in units of the truncation
  uint32_t seed = 1;
};

// Blocks whose voxels come within the truncation band of the surface, inside [min, max].
TsdfBlockMap sample_sdf_blocks(const SdfScene& scene, const SdfSampling& sampling);

}  // namespace slamcast::mc
