#include "slamcast/mc/lod.h"

#include <array>

#include "slamcast/core/error.h"
#include "slamcast/mc/tables.h"

namespace slamcast::mc {
namespace {

// Centroid of the cut-edge midpoints of each case, relative to the cube's voxel.
std::array<Vec3f, 256> make_case_centroids() {
  std::array<Vec3f, 256> out{};
  const McTables& tables = mc_tables();
  for (int c = 1; c < 255; ++c) {
    Vec3f sum{};
    int n = 0;
    for (int e = 0; e < 12; ++e) {
      if (((tables.cut_edges[c] >> e) & 1) == 0) continue;
      const auto o = edge_origin(e);
      Vec3f p{static_cast<float>(o[0]), static_cast<float>(o[1]), static_cast<float>(o[2])};
      (kEdgeAxis[e] == 0 ? p.x : kEdgeAxis[e] == 1 ? p.y : p.z) += 0.5f;
      sum += p;
      ++n;
    }
    out[c] = sum / static_cast<float>(n);
  }
  return out;
}

}  // namespace

void PointCloud::clear() {
  positions.clear();
  colours.clear();
}

void PointCloud::append(const PointCloud& other) {
  positions.insert(positions.end(), other.positions.begin(), other.positions.end());
  colours.insert(colours.end(), other.colours.begin(), other.colours.end());
}

void append_lod_points(BlockKey key, const McBlock& block, float voxel_size, int level, PointCloud& points) {
  require(level >= 0 && level < kLodLevels, ErrorCode::kInvalidArgument, "LoD level must be 0, 1 or 2");
  static const std::array<Vec3f, 256> centroids = make_case_centroids();
  const int side = lod_group_side(level);
  const BlockCoord c = key.coord();
  const Vec3f origin{static_cast<float>(c.x * kBlockSide), static_cast<float>(c.y * kBlockSide),
                     static_cast<float>(c.z * kBlockSide)};
  for (int gz = 0; gz < kBlockSide; gz += side) {
    for (int gy = 0; gy < kBlockSide; gy += side) {
      for (int gx = 0; gx < kBlockSide; gx += side) {
        Vec3f sum{};
        uint32_t r = 0, g = 0, b = 0, n = 0;
        for (int z = gz; z < gz + side; ++z) {
          for (int y = gy; y < gy + side; ++y) {
            for (int x = gx; x < gx + side; ++x) {
              const McVoxel& v = block.voxels[voxel_index(x, y, z)];
              if (!v.has_surface()) continue;
              sum += Vec3f{static_cast<float>(x), static_cast<float>(y), static_cast<float>(z)} + centroids[v.mc_case];
              r += v.r;
              g += v.g;
              b += v.b;
              ++n;
            }
          }
        }
        if (n == 0) continue;
        const uint32_t h = n / 2;
        points.positions.push_back((origin + sum / static_cast<float>(n)) * voxel_size);
        points.colours.push_back(Rgb8{static_cast<uint8_t>((r + h) / n), static_cast<uint8_t>((g + h) / n),
                                      static_cast<uint8_t>((b + h) / n)});
      }
    }
  }
}

}  // namespace slamcast::mc
