#pragma once
// Raycasting the resident model: march each pixel ray through the block map,
// skipping absent blocks in one step to where the ray leaves them, striding by
// the stored distance inside the band, and placing the surface at the
// positive-to-negative crossing by trilinear interpolation of the TSDF.

#include "common/volume.h"
#include "slamcast/hashing/view.h"

namespace slamcast::fusion::detail {

using BlockMapView = hashing::MapView<BlockKey, uint32_t>;

// The resident model as kernels and host loops read it, while nothing changes
// the block map (a raycast runs on the backend's stream, or under the storage
// lock, between allocations): lookups use the map's unchanging reads.
struct ModelView {
  BlockMapView map;
  const TsdfBlock* pool = nullptr;
  VolumeParams volume;
};

// The last block looked up by one ray (consecutive samples mostly share it).
struct BlockCache {
  uint64_t key = ~uint64_t{0};
  const TsdfBlock* block = nullptr;
};

SLAMCAST_HD SLAMCAST_DEVICE_NOINLINE const TsdfBlock* resident_block(const ModelView& m, BlockKey key) {
  uint32_t value;
  if (!m.map.find_unchanging(key, &value) || on_host(value)) return nullptr;
  return m.pool + value;
}

SLAMCAST_HD SLAMCAST_FORCEINLINE const TsdfBlock* cached_block(const ModelView& m, const Vec3i& b, BlockCache& cache) {
  if (!block_in_range(b)) return nullptr;
  const BlockKey key(b.x, b.y, b.z);
  if (key.packed() != cache.key) {
    cache.key = key.packed();
    cache.block = resident_block(m, key);
  }
  return cache.block;
}

SLAMCAST_HD SLAMCAST_FORCEINLINE const TsdfVoxel* voxel_at(const ModelView& m, const Vec3i& g, BlockCache& cache) {
  const TsdfBlock* b = cached_block(m, block_of_voxel(g), cache);
  return b ? &b->voxels[local_index(g)] : nullptr;
}

// Trilinear TSDF at world point p; false unless all eight voxels are observed.
SLAMCAST_HD SLAMCAST_DEVICE_NOINLINE bool trilinear_tsdf(const ModelView& m, const Vec3f& p, BlockCache& cache,
                                                         float* out) {
  const float gx = p.x * m.volume.inv_voxel_size;
  const float gy = p.y * m.volume.inv_voxel_size;
  const float gz = p.z * m.volume.inv_voxel_size;
  const int ix = floor_to_int(gx), iy = floor_to_int(gy), iz = floor_to_int(gz);
  const float fx = gx - static_cast<float>(ix), fy = gy - static_cast<float>(iy), fz = gz - static_cast<float>(iz);
  // The cell's corners lie in one block (343 of 512 cells) or, across block
  // faces, in up to two per axis: each is looked up once (a one-block cache
  // would alternate between them corner by corner). Corner i = (cx, cy, cz) is
  // in the block offset by the bits of i that cross a face, a subset of i's
  // bits, so that block was looked up at or before corner i. One lookup site in
  // a loop that is not unrolled: the kernels that call this stay small enough
  // for the GPU's instruction cache.
  const unsigned crossing = ((ix & 7) == 7 ? 1u : 0u) | ((iy & 7) == 7 ? 2u : 0u) | ((iz & 7) == 7 ? 4u : 0u);
  const Vec3i b = block_of_voxel(Vec3i{ix, iy, iz});
  const TsdfBlock* corner_block[8];
  float sum = 0.0f;
SLAMCAST_DEVICE_NO_UNROLL
  for (unsigned i = 0; i < 8; ++i) {
    const unsigned offset = i & crossing;
    const TsdfBlock* block =
        offset == i ? cached_block(m, Vec3i{b.x + int(i & 1), b.y + int((i >> 1) & 1), b.z + int((i >> 2) & 1)}, cache)
                    : corner_block[offset];
    corner_block[i] = block;
    if (!block) return false;
    const Vec3i g{ix + int(i & 1), iy + int((i >> 1) & 1), iz + int((i >> 2) & 1)};
    const TsdfVoxel& v = block->voxels[local_index(g)];
    if (!(v.weight > 0.0f)) return false;
    const float w = ((i & 1) ? fx : 1.0f - fx) * ((i & 2) ? fy : 1.0f - fy) * ((i & 4) ? fz : 1.0f - fz);
    sum += w * v.tsdf;
  }
  *out = sum;
  return true;
}

// Ray parameter z at which origin + z * dir leaves block b.
SLAMCAST_HD SLAMCAST_FORCEINLINE float block_exit(const Vec3f& origin, const Vec3f& dir, const Vec3i& b,
                                                  const VolumeParams& vp) {
  const float half = 0.5f * vp.voxel_size;
  const float lo[3] = {static_cast<float>(b.x * kBlockSide) * vp.voxel_size - half,
                       static_cast<float>(b.y * kBlockSide) * vp.voxel_size - half,
                       static_cast<float>(b.z * kBlockSide) * vp.voxel_size - half};
  const float o[3] = {origin.x, origin.y, origin.z};
  const float d[3] = {dir.x, dir.y, dir.z};
  float t = INFINITY;
  for (int i = 0; i < 3; ++i) {
    if (d[i] > 0.0f) t = min_f(t, (lo[i] + vp.block_size - o[i]) / d[i]);
    if (d[i] < 0.0f) t = min_f(t, (lo[i] - o[i]) / d[i]);
  }
  return t;
}

struct RayHit {
  bool hit = false;
  float z = 0.0f;  // camera depth
  Vec3f point;     // world
  Rgb8 color;
};

inline constexpr int kMaxRaySteps = 4096;
inline constexpr int kRaycastRefinements = 4;
inline constexpr int kBracketSteps = 2;

// Casts origin + z * dir for z in [z_begin, z_end]; dir is the world-space ray of
// a pixel scaled so that z is the camera depth, ray_length = |dir|.
SLAMCAST_HD inline RayHit cast_ray(const ModelView& m, const Vec3f& origin, const Vec3f& dir, float ray_length,
                                   float z_begin, float z_end) {
  const VolumeParams& vp = m.volume;
  const float voxel_step = vp.voxel_size / ray_length;
  const float nudge = 0.01f * voxel_step;
  BlockCache cache;
  RayHit hit;
  float z = z_begin;
  float prev_z = 0.0f, prev_f = 0.0f;
  bool have_prev = false;
  for (int i = 0; i < kMaxRaySteps && z <= z_end; ++i) {
    const Vec3f p = origin + dir * z;
    const Vec3i g = voxel_of_point(p, vp.inv_voxel_size);
    const Vec3i b = block_of_voxel(g);
    const TsdfBlock* block = cached_block(m, b, cache);
    if (!block) {
      have_prev = false;
      z = max_f(block_exit(origin, dir, b, vp), z) + nudge;
      continue;
    }
    const TsdfVoxel& v = block->voxels[local_index(g)];
    if (!(v.weight > 0.0f)) {
      have_prev = false;
      z += voxel_step;
      continue;
    }
    if (v.tsdf < 0.0f) {
      if (!have_prev) {  // entered a surface from behind or from the unknown
        z += voxel_step;
        continue;
      }
      // Crossing between prev_z and z by the nearest voxels; the trilinear TSDF
      // brackets it exactly: a sample can sit in a voxel whose centre is in
      // front of the surface while the point itself is behind it, so the ends
      // move out by voxel steps until their trilinear values have the signs.
      float za = prev_z, zb = z, fa = prev_f, fb = v.tsdf;
      float ta = 0.0f, tb = 0.0f;
      bool bracketed = trilinear_tsdf(m, origin + dir * za, cache, &ta) && trilinear_tsdf(m, origin + dir * zb, cache, &tb);
      for (int back = 0; bracketed && !(ta > 0.0f) && back < kBracketSteps; ++back) {
        za -= voxel_step;
        bracketed = trilinear_tsdf(m, origin + dir * za, cache, &ta);
      }
      for (int ahead = 0; bracketed && !(tb < 0.0f) && ahead < kBracketSteps; ++ahead) {
        zb += voxel_step;
        bracketed = trilinear_tsdf(m, origin + dir * zb, cache, &tb);
      }
      if (bracketed && ta > 0.0f && tb < 0.0f) {
        fa = ta;
        fb = tb;
      } else {
        za = prev_z;
        zb = z;
      }
      // Regula falsi on the trilinear TSDF (Illinois variant: a side kept twice
      // has its value halved), so the hit does not depend on where the march
      // happened to step.
      float zh = za + (zb - za) * fa / (fa - fb);
      int kept = 0;
      for (int refine = 0; refine < kRaycastRefinements; ++refine) {
        float fm;
        if (!trilinear_tsdf(m, origin + dir * zh, cache, &fm)) break;
        if (fm > 0.0f) {
          za = zh;
          fa = fm;
          if (kept == -1) fb *= 0.5f;
          kept = -1;
        } else if (fm < 0.0f) {
          zb = zh;
          fb = fm;
          if (kept == 1) fa *= 0.5f;
          kept = 1;
        } else {
          break;
        }
        zh = za + (zb - za) * fa / (fa - fb);
      }
      hit.hit = true;
      hit.z = zh;
      hit.point = origin + dir * zh;
      const TsdfVoxel* c = voxel_at(m, voxel_of_point(hit.point, vp.inv_voxel_size), cache);
      const TsdfVoxel& cv = (c && c->weight > 0.0f) ? *c : v;
      hit.color = Rgb8{cv.r, cv.g, cv.b};
      return hit;
    }
    have_prev = true;
    prev_z = z;
    prev_f = v.tsdf;
    z += max_f(v.tsdf * vp.truncation, vp.voxel_size) / ray_length;
  }
  return hit;
}

// Unit normal of the surface at pixel (x, y) of a raycast point map from its
// four neighbours, facing the camera at `eye`; false at borders, holes and
// depth discontinuities wider than max_gap.
SLAMCAST_HD inline bool point_map_normal(const Vec3f* points, const float* depth, int width, int height, int x, int y,
                                         const Vec3f& eye, float max_gap, Vec3f* normal) {
  if (x <= 0 || y <= 0 || x >= width - 1 || y >= height - 1) return false;
  const int i = y * width + x;
  if (!(depth[i] > 0.0f && depth[i - 1] > 0.0f && depth[i + 1] > 0.0f && depth[i - width] > 0.0f &&
        depth[i + width] > 0.0f)) {
    return false;
  }
  const Vec3f dx = points[i + 1] - points[i - 1];
  const Vec3f dy = points[i + width] - points[i - width];
  if (norm(dx) > max_gap || norm(dy) > max_gap) return false;
  Vec3f n = normalized(cross(dx, dy));
  if (!(dot(n, n) > 0.5f)) return false;
  if (dot(n, points[i] - eye) > 0.0f) n = -n;
  *normal = n;
  return true;
}

}  // namespace slamcast::fusion::detail
