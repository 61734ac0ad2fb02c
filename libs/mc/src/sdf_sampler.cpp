#include "slamcast/mc/sdf_sampler.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "slamcast/core/error.h"
#include "slamcast/core/hash.h"
#include "slamcast/core/thread_pool.h"

namespace slamcast::mc {
namespace {

uint64_t voxel_hash(int32_t x, int32_t y, int32_t z, uint32_t seed, uint32_t salt) {
  const uint64_t v = (static_cast<uint64_t>(static_cast<uint32_t>(x)) * 0x9E3779B97F4A7C15ull) ^
                     (static_cast<uint64_t>(static_cast<uint32_t>(y)) * 0xC2B2AE3D27D4EB4Full) ^
                     (static_cast<uint64_t>(static_cast<uint32_t>(z)) * 0x165667B19E3779F9ull) ^
                     (static_cast<uint64_t>(seed) << 32 | salt);
  return MixHash{}(v);
}

// Uniform in [-1, 1).
float unit_noise(uint64_t h) { return static_cast<float>(h >> 40) / static_cast<float>(1 << 23) - 1.0f; }

uint8_t clamp_byte(float v) { return static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L)); }

Rgb8 texture(Rgb8 base, Vec3f p) {
  // Smooth shading plus a 10 cm checker, so colours have gradients and edges.
  const float shade = 0.8f + 0.2f * std::sin(6.0f * p.x + 4.0f * p.y + 5.0f * p.z);
  const int checker = (static_cast<int>(std::floor(p.x * 10.0f)) + static_cast<int>(std::floor(p.y * 10.0f)) +
                       static_cast<int>(std::floor(p.z * 10.0f))) &
                      1;
  const float f = shade * (checker != 0 ? 0.85f : 1.0f);
  return Rgb8{clamp_byte(base.r * f), clamp_byte(base.g * f), clamp_byte(base.b * f)};
}

}  // namespace

void SdfScene::add_sphere(Vec3f centre, float radius, Rgb8 colour) {
  require(radius > 0.0f, ErrorCode::kInvalidArgument, "sphere radius must be positive");
  primitives_.push_back({Kind::kSphere, centre, {radius, 0, 0}, colour});
}

void SdfScene::add_box(Vec3f centre, Vec3f half_extents, Rgb8 colour) {
  require(half_extents.x > 0 && half_extents.y > 0 && half_extents.z > 0, ErrorCode::kInvalidArgument,
          "box half extents must be positive");
  primitives_.push_back({Kind::kBox, centre, half_extents, colour});
}

void SdfScene::add_plane(Vec3f normal, float offset, Rgb8 colour) {
  const float n = norm(normal);
  require(n > 0.0f, ErrorCode::kInvalidArgument, "plane normal must not be zero");
  primitives_.push_back({Kind::kPlane, normal / n, {offset / n, 0, 0}, colour});
}

float SdfScene::distance(Vec3f p, Rgb8* colour) const {
  float best = std::numeric_limits<float>::max();
  const Primitive* nearest = nullptr;
  for (const Primitive& q : primitives_) {
    float d = 0.0f;
    switch (q.kind) {
      case Kind::kSphere:
        d = norm(p - q.a) - q.b.x;
        break;
      case Kind::kBox: {
        const Vec3f o = p - q.a;
        const Vec3f e{std::fabs(o.x) - q.b.x, std::fabs(o.y) - q.b.y, std::fabs(o.z) - q.b.z};
        const Vec3f outside = cwise_max(e, Vec3f{});
        d = norm(outside) + std::min(std::max(e.x, std::max(e.y, e.z)), 0.0f);
        break;
      }
      case Kind::kPlane:
        d = dot(q.a, p) - q.b.x;
        break;
    }
    if (d < best) {
      best = d;
      nearest = &q;
    }
  }
  if (colour != nullptr) *colour = nearest != nullptr ? texture(nearest->colour, p) : Rgb8{};
  return best;
}

SdfScene SdfScene::room() {
  SdfScene s;
  s.add_plane({0, 0, 1}, 0.0f, {150, 140, 120});                       // floor
  s.add_plane({1, 0, 0}, 0.0f, {200, 200, 190});                       // wall
  s.add_plane({0, 1, 0}, 0.0f, {180, 190, 205});                       // wall
  s.add_box({1.5f, 1.5f, 0.72f}, {0.6f, 0.4f, 0.03f}, {120, 80, 50});  // table top
  for (float dx : {-0.55f, 0.55f}) {
    for (float dy : {-0.35f, 0.35f}) s.add_box({1.5f + dx, 1.5f + dy, 0.35f}, {0.03f, 0.03f, 0.35f}, {60, 60, 60});
  }
  s.add_sphere({1.3f, 1.4f, 0.85f}, 0.1f, {200, 40, 40});
  s.add_box({1.8f, 1.6f, 0.82f}, {0.08f, 0.1f, 0.07f}, {40, 90, 200});
  s.add_sphere({2.2f, 0.7f, 0.25f}, 0.25f, {60, 170, 60});
  s.add_box({0.3f, 2.2f, 0.5f}, {0.25f, 0.5f, 0.5f}, {230, 220, 200});  // cabinet against the wall
  return s;
}

TsdfBlockMap sample_sdf_blocks(const SdfScene& scene, const SdfSampling& sp) {
  require(sp.voxel_size > 0.0f && sp.truncation > 0.0f, ErrorCode::kInvalidArgument,
          "voxel size and truncation must be positive");
  const float block_size = sp.voxel_size * kBlockSide;
  auto block_range = [&](float lo, float hi, int32_t& first, int32_t& last) {
    first = static_cast<int32_t>(std::floor(lo / block_size));
    last = static_cast<int32_t>(std::floor(hi / block_size));
    require(BlockKey::in_range(first, first, first) && BlockKey::in_range(last, last, last),
            ErrorCode::kInvalidArgument, "sampled region exceeds the block key range");
  };
  int32_t bx0, bx1, by0, by1, bz0, bz1;
  block_range(sp.min.x, sp.max.x, bx0, bx1);
  block_range(sp.min.y, sp.max.y, by0, by1);
  block_range(sp.min.z, sp.max.z, bz0, bz1);

  // Candidates: blocks whose centre lies within the band plus the block's half diagonal.
  const float reach = sp.truncation + 0.5f * std::sqrt(3.0f) * block_size;
  std::vector<BlockKey> candidates;
  for (int32_t z = bz0; z <= bz1; ++z) {
    for (int32_t y = by0; y <= by1; ++y) {
      for (int32_t x = bx0; x <= bx1; ++x) {
        const Vec3f centre = Vec3f{x + 0.4375f, y + 0.4375f, z + 0.4375f} * block_size;
        if (std::fabs(scene.distance(centre)) <= reach) candidates.emplace_back(x, y, z);
      }
    }
  }

  // Sampled in chunks so that the scratch blocks stay small.
  constexpr size_t kChunk = 4096;
  TsdfBlockMap out;
  std::vector<TsdfBlock> blocks(std::min(kChunk, candidates.size()));
  std::vector<uint8_t> keep(blocks.size(), 0);
  for (size_t chunk = 0; chunk < candidates.size(); chunk += kChunk) {
    const size_t chunk_size = std::min(kChunk, candidates.size() - chunk);
    ThreadPool::shared().parallel_for(0, chunk_size, 16, [&](size_t begin, size_t end) {
      for (size_t i = begin; i < end; ++i) {
        const BlockCoord b = candidates[chunk + i].coord();
        TsdfBlock& block = blocks[i];
        block = TsdfBlock{};
        bool near_surface = false;
        for (int z = 0; z < kBlockSide; ++z) {
          for (int y = 0; y < kBlockSide; ++y) {
            for (int x = 0; x < kBlockSide; ++x) {
              const int32_t gx = b.x * kBlockSide + x, gy = b.y * kBlockSide + y, gz = b.z * kBlockSide + z;
              const Vec3f p = Vec3f{float(gx), float(gy), float(gz)} * sp.voxel_size;
              const bool inside_region = p.x >= sp.min.x && p.y >= sp.min.y && p.z >= sp.min.z && p.x <= sp.max.x &&
                                         p.y <= sp.max.y && p.z <= sp.max.z;
              if (!inside_region) continue;
              Rgb8 base;
              const float d = scene.distance(p, &base) +
                              sp.tsdf_noise * sp.truncation * unit_noise(voxel_hash(gx, gy, gz, sp.seed, 1));
              if (d < -sp.truncation) continue;  // behind the band: never observed
              TsdfVoxel& v = block.at(x, y, z);
              v.tsdf = std::clamp(d / sp.truncation, -1.0f, 1.0f);
              v.weight = static_cast<float>(1 + voxel_hash(gx, gy, gz, sp.seed, 2) % 16);
              if (std::fabs(d) < sp.truncation) {
                near_surface = true;
                const uint64_t h = voxel_hash(gx, gy, gz, sp.seed, 3);
                auto noisy = [&](uint8_t c, int shift) {
                  const int n = sp.colour_noise == 0
                                    ? 0
                                    : static_cast<int>((h >> shift) % (2 * sp.colour_noise + 1)) - sp.colour_noise;
                  return static_cast<uint8_t>(std::clamp(c + n, 0, 255));
                };
                v.r = noisy(base.r, 0);
                v.g = noisy(base.g, 16);
                v.b = noisy(base.b, 32);
              }
            }
          }
        }
        keep[i] = near_surface ? 1 : 0;
      }
    });

    for (size_t i = 0; i < chunk_size; ++i) {
      if (keep[i] != 0) out.emplace(candidates[chunk + i], blocks[i]);
    }
  }
  return out;
}

}  // namespace slamcast::mc
