#include "test_blocks.h"

#include <array>
#include <map>
#include <tuple>

#include "slamcast/mc/convert.h"

namespace slamcast::mc::test {

TsdfBlock random_tsdf_block(std::mt19937& rng, double unobserved) {
  std::uniform_real_distribution<float> tsdf(-1.0f, 1.0f);
  std::bernoulli_distribution hole(unobserved);
  std::uniform_int_distribution<int> byte(0, 255);
  TsdfBlock b;
  for (TsdfVoxel& v : b.voxels) {
    v.tsdf = tsdf(rng);
    v.weight = hole(rng) ? 0.0f : 1.0f + static_cast<float>(byte(rng) % 20);
    v.r = static_cast<uint8_t>(byte(rng));
    v.g = static_cast<uint8_t>(byte(rng));
    v.b = static_cast<uint8_t>(byte(rng));
  }
  return b;
}

namespace {

const TsdfVoxel* global_voxel(const TsdfBlockMap& map, int64_t x, int64_t y, int64_t z) {
  auto floor8 = [](int64_t v) { return v >= 0 ? v / 8 : -((-v + 7) / 8); };
  const int64_t bx = floor8(x), by = floor8(y), bz = floor8(z);
  if (!BlockKey::in_range(static_cast<int32_t>(bx), static_cast<int32_t>(by), static_cast<int32_t>(bz)) ||
      bx != static_cast<int32_t>(bx) || by != static_cast<int32_t>(by) || bz != static_cast<int32_t>(bz)) {
    return nullptr;
  }
  auto it = map.find(BlockKey(static_cast<int32_t>(bx), static_cast<int32_t>(by), static_cast<int32_t>(bz)));
  if (it == map.end()) return nullptr;
  return &it->second.at(static_cast<int>(x - 8 * bx), static_cast<int>(y - 8 * by), static_cast<int>(z - 8 * bz));
}

}  // namespace

McBlock reference_mc_block(const TsdfBlockMap& map, BlockKey key) {
  // Corner order written out by hand (tables.h): bit i <-> offset.
  static constexpr int kOffsets[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                                         {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
  McBlock out;
  if (map.find(key) == map.end()) return out;
  for (int z = 0; z < 8; ++z)
    for (int y = 0; y < 8; ++y)
      for (int x = 0; x < 8; ++x) {
        const int64_t gx = int64_t{key.x()} * 8 + x, gy = int64_t{key.y()} * 8 + y, gz = int64_t{key.z()} * 8 + z;
        int c = 0;
        bool observed = true;
        for (int i = 0; i < 8; ++i) {
          const TsdfVoxel* v = global_voxel(map, gx + kOffsets[i][0], gy + kOffsets[i][1], gz + kOffsets[i][2]);
          if (v == nullptr || v->weight <= 0.0f) {
            observed = false;
            break;
          }
          if (v->tsdf < 0.0f) c |= 1 << i;
        }
        if (!observed || c == 0 || c == 255) continue;
        const TsdfVoxel* self = global_voxel(map, gx, gy, gz);
        out.at(x, y, z) = McVoxel{static_cast<uint8_t>(c), self->r, self->g, self->b};
      }
  return out;
}

Mesh mesh_all_blocks(const TsdfBlockMap& map, float voxel_size) {
  Mesh mesh;
  for (const auto& [key, block] : map) {
    append_mc_block_mesh(key, convert_block(key, map_lookup(map)), voxel_size, mesh);
  }
  return mesh;
}

EdgeReport check_edges(const Mesh& mesh) {
  using P = std::tuple<float, float, float>;
  std::map<P, uint32_t> weld;
  std::vector<uint32_t> id(mesh.positions.size());
  for (size_t i = 0; i < mesh.positions.size(); ++i) {
    const Vec3f& p = mesh.positions[i];
    id[i] = weld.emplace(P{p.x, p.y, p.z}, static_cast<uint32_t>(weld.size())).first->second;
  }
  // Per undirected edge: uses in the (low, high) and (high, low) direction.
  std::map<std::pair<uint32_t, uint32_t>, std::array<int, 2>> edges;
  EdgeReport r;
  r.triangles = mesh.triangle_count();
  for (size_t t = 0; t < mesh.indices.size(); t += 3) {
    const uint32_t v[3] = {id[mesh.indices[t]], id[mesh.indices[t + 1]], id[mesh.indices[t + 2]]};
    if (v[0] == v[1] || v[1] == v[2] || v[0] == v[2]) {
      ++r.degenerate;
      continue;
    }
    for (int k = 0; k < 3; ++k) {
      const uint32_t a = v[k], b = v[(k + 1) % 3];
      auto& e = edges[{std::min(a, b), std::max(a, b)}];
      ++e[a < b ? 0 : 1];
    }
  }
  r.edges = edges.size();
  for (const auto& [key, uses] : edges) {
    const int n = uses[0] + uses[1];
    if (n == 1) ++r.boundary;
    if (n > 2) ++r.nonmanifold;
    if (n == 2 && uses[0] != 1) ++r.misoriented;
  }
  return r;
}

}  // namespace slamcast::mc::test
