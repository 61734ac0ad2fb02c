#include "slamcast/fusion/surface.h"

#include <algorithm>
#include <tuple>
#include <unordered_map>

#include "slamcast/core/error.h"

namespace slamcast::fusion {
namespace {

struct Edge {
  int32_t x, y, z;  // global voxel coordinates of the lower end
  int32_t axis;     // 0, 1, 2
  friend bool operator<(const Edge& a, const Edge& b) {
    return std::tie(a.z, a.y, a.x, a.axis) < std::tie(b.z, b.y, b.x, b.axis);
  }
  friend bool operator==(const Edge& a, const Edge& b) = default;
};

class VoxelLookup {
 public:
  explicit VoxelLookup(std::span<const BlockRecord> blocks) {
    index_.reserve(blocks.size() * 2);
    for (const BlockRecord& b : blocks) index_[b.key.packed()] = &b.block;
  }
  // nullptr when the block is absent or the voxel unobserved.
  const TsdfVoxel* at(int32_t x, int32_t y, int32_t z) const {
    const int32_t bx = x >> 3, by = y >> 3, bz = z >> 3;
    if (!BlockKey::in_range(bx, by, bz)) return nullptr;
    const auto it = index_.find(BlockKey(bx, by, bz).packed());
    if (it == index_.end()) return nullptr;
    const TsdfVoxel& v = it->second->at(x & 7, y & 7, z & 7);
    return v.observed() ? &v : nullptr;
  }

 private:
  std::unordered_map<uint64_t, const TsdfBlock*> index_;
};

constexpr int kCorner[8][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}, {0, 0, 1}, {1, 0, 1}, {0, 1, 1}, {1, 1, 1}};

}  // namespace

std::vector<SurfacePoint> surface_points(std::span<const BlockRecord> blocks, float voxel_size) {
  require(voxel_size > 0.0f, ErrorCode::kInvalidArgument, "surface_points: voxel_size must be positive");
  const VoxelLookup lookup(blocks);
  std::vector<Edge> edges;
  for (const BlockRecord& b : blocks) {
    const BlockCoord c = b.key.coord();
    for (int z = 0; z < kBlockSide; ++z) {
      for (int y = 0; y < kBlockSide; ++y) {
        for (int x = 0; x < kBlockSide; ++x) {
          if (!b.block.at(x, y, z).observed()) continue;
          const int32_t gx = c.x * kBlockSide + x, gy = c.y * kBlockSide + y, gz = c.z * kBlockSide + z;
          const TsdfVoxel* corner[8];
          bool complete = true;
          int inside = 0;
          for (int i = 0; i < 8 && complete; ++i) {
            corner[i] = lookup.at(gx + kCorner[i][0], gy + kCorner[i][1], gz + kCorner[i][2]);
            complete = corner[i] != nullptr;
            if (complete && corner[i]->tsdf < 0.0f) inside |= 1 << i;
          }
          if (!complete || inside == 0 || inside == 255) continue;
          // Edges of the cube: corner pairs that differ in one coordinate bit.
          for (int i = 0; i < 8; ++i) {
            for (int axis = 0; axis < 3; ++axis) {
              const int j = i | (1 << axis);
              if (j == i) continue;
              if (((inside >> i) & 1) == ((inside >> j) & 1)) continue;
              edges.push_back({gx + kCorner[i][0], gy + kCorner[i][1], gz + kCorner[i][2], axis});
            }
          }
        }
      }
    }
  }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  std::vector<SurfacePoint> points;
  points.reserve(edges.size());
  for (const Edge& e : edges) {
    const TsdfVoxel* a = lookup.at(e.x, e.y, e.z);
    const TsdfVoxel* b = lookup.at(e.x + (e.axis == 0), e.y + (e.axis == 1), e.z + (e.axis == 2));
    const float t = a->tsdf / (a->tsdf - b->tsdf);
    Vec3f p{static_cast<float>(e.x), static_cast<float>(e.y), static_cast<float>(e.z)};
    (e.axis == 0 ? p.x : e.axis == 1 ? p.y : p.z) += t;
    auto mix = [t](uint8_t u, uint8_t v) {
      return static_cast<uint8_t>(static_cast<float>(u) + t * (static_cast<float>(v) - static_cast<float>(u)) + 0.5f);
    };
    points.push_back({p * voxel_size, Rgb8{mix(a->r, b->r), mix(a->g, b->g), mix(a->b, b->b)}});
  }
  return points;
}

}  // namespace slamcast::fusion
