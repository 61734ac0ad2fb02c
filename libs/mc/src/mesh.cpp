#include "slamcast/mc/mesh.h"

#include <array>

#include "slamcast/mc/tables.h"

namespace slamcast::mc {
namespace {

constexpr int kLattice = kBlockSide + 1;
constexpr int kLatticePoints = kLattice * kLattice * kLattice;

constexpr int lattice_index(int x, int y, int z) { return x + kLattice * y + kLattice * kLattice * z; }

// Vertex slot of cube edge e relative to the slot base of the cube's voxel: one slot per
// (axis, lattice point) so the cubes that share an edge share its vertex.
constexpr std::array<int, 12> make_edge_slot_offsets() {
  std::array<int, 12> out{};
  for (int e = 0; e < 12; ++e) {
    const auto o = edge_origin(e);
    out[e] = kEdgeAxis[e] * kLatticePoints + lattice_index(o[0], o[1], o[2]);
  }
  return out;
}
constexpr std::array<int, 12> kEdgeSlotOffset = make_edge_slot_offsets();

// Per-thread vertex slots of the block being meshed; a generation stamp avoids clearing them.
struct VertexSlots {
  std::array<uint32_t, 3 * kLatticePoints> stamp{};
  std::array<uint32_t, 3 * kLatticePoints> vertex{};
  uint32_t generation = 0;

  void next_block() {
    if (++generation == 0) {
      stamp.fill(0);
      generation = 1;
    }
  }
};

thread_local VertexSlots t_slots;

struct ColourSum {
  uint32_t r = 0, g = 0, b = 0, n = 0;
  int last_cube = -1;  // each cube counts once, however many of its triangles use the vertex
};
thread_local std::vector<ColourSum> t_colour_sums;

Vec3f lattice_position(const BlockCoord& block, const std::array<int, 3>& local, int axis, float t, float voxel_size) {
  float p[3];
  const int32_t base[3] = {block.x * kBlockSide, block.y * kBlockSide, block.z * kBlockSide};
  for (int d = 0; d < 3; ++d) p[d] = static_cast<float>(base[d] + local[d]);
  p[axis] += t;
  return Vec3f{p[0], p[1], p[2]} * voxel_size;
}

// The TSDF voxel at local lattice point (x, y, z), each in [0, 8], or nullptr when its block
// is absent.
const TsdfVoxel* corner_voxel(const TsdfNeighbourhood& n, int x, int y, int z) {
  const TsdfBlock* b = n.blocks[(x >> 3) + 2 * (y >> 3) + 4 * (z >> 3)];
  return b == nullptr ? nullptr : &b->voxels[voxel_index(x & 7, y & 7, z & 7)];
}

}  // namespace

void Mesh::clear() {
  positions.clear();
  colours.clear();
  indices.clear();
}

void Mesh::append(const Mesh& other) {
  const auto offset = static_cast<uint32_t>(positions.size());
  positions.insert(positions.end(), other.positions.begin(), other.positions.end());
  colours.insert(colours.end(), other.colours.begin(), other.colours.end());
  // Inserting then offsetting keeps the vector's geometric growth (an exact
  // reserve per call made merging many small meshes quadratic).
  const size_t first = indices.size();
  indices.insert(indices.end(), other.indices.begin(), other.indices.end());
  for (size_t i = first; i < indices.size(); ++i) indices[i] += offset;
}

void append_mc_block_mesh(BlockKey key, const McBlock& block, float voxel_size, Mesh& mesh) {
  const McTables& tables = mc_tables();
  VertexSlots& slots = t_slots;
  slots.next_block();
  std::vector<ColourSum>& sums = t_colour_sums;
  sums.clear();
  const BlockCoord coord = key.coord();
  const auto first_vertex = static_cast<uint32_t>(mesh.positions.size());

  for (int z = 0; z < kBlockSide; ++z) {
    for (int y = 0; y < kBlockSide; ++y) {
      for (int x = 0; x < kBlockSide; ++x) {
        const McVoxel& v = block.voxels[voxel_index(x, y, z)];
        if (v.mc_case == 0) continue;
        const CaseTriangles& tri = tables.triangles[v.mc_case];
        const int slot_base = lattice_index(x, y, z);
        for (int i = 0; i < 3 * tri.count; ++i) {
          const int e = tri.edges[i];
          const int slot = slot_base + kEdgeSlotOffset[e];
          uint32_t local;
          if (slots.stamp[slot] == slots.generation) {
            local = slots.vertex[slot];
          } else {
            local = static_cast<uint32_t>(sums.size());
            slots.stamp[slot] = slots.generation;
            slots.vertex[slot] = local;
            sums.emplace_back();
            const auto o = edge_origin(e);
            mesh.positions.push_back(
                lattice_position(coord, {x + o[0], y + o[1], z + o[2]}, kEdgeAxis[e], 0.5f, voxel_size));
          }
          ColourSum& s = sums[local];
          if (s.last_cube != slot_base) {
            s.last_cube = slot_base;
            s.r += v.r;
            s.g += v.g;
            s.b += v.b;
            ++s.n;
          }
          mesh.indices.push_back(first_vertex + local);
        }
      }
    }
  }
  mesh.colours.reserve(mesh.positions.size());
  for (const ColourSum& s : sums) {
    const uint32_t h = s.n / 2;
    mesh.colours.push_back(Rgb8{static_cast<uint8_t>((s.r + h) / s.n), static_cast<uint8_t>((s.g + h) / s.n),
                                static_cast<uint8_t>((s.b + h) / s.n)});
  }
}

void append_tsdf_block_mesh(BlockKey key, const TsdfNeighbourhood& n, float voxel_size, Mesh& mesh) {
  if (n.blocks[0] == nullptr) return;
  const McTables& tables = mc_tables();
  VertexSlots& slots = t_slots;
  slots.next_block();
  const BlockCoord coord = key.coord();
  const auto first_vertex = static_cast<uint32_t>(mesh.positions.size());
  uint32_t vertices = 0;

  for (int z = 0; z < kBlockSide; ++z) {
    for (int y = 0; y < kBlockSide; ++y) {
      for (int x = 0; x < kBlockSide; ++x) {
        const TsdfVoxel* corners[8];
        bool present = true;
        for (int c = 0; c < 8 && present; ++c) {
          corners[c] = corner_voxel(n, x + kCornerOffset[c][0], y + kCornerOffset[c][1], z + kCornerOffset[c][2]);
          present = corners[c] != nullptr;
        }
        if (!present) continue;
        const uint8_t mc_case = cube_case(corners);
        if (mc_case == 0) continue;
        const CaseTriangles& tri = tables.triangles[mc_case];
        const int slot_base = lattice_index(x, y, z);
        for (int i = 0; i < 3 * tri.count; ++i) {
          const int e = tri.edges[i];
          const int slot = slot_base + kEdgeSlotOffset[e];
          if (slots.stamp[slot] != slots.generation) {
            slots.stamp[slot] = slots.generation;
            slots.vertex[slot] = vertices++;
            const TsdfVoxel& a = *corners[kEdgeCorners[e][0]];
            const TsdfVoxel& b = *corners[kEdgeCorners[e][1]];
            float t = a.tsdf / (a.tsdf - b.tsdf);
            t = t < 0.0f ? 0.0f : (t > 1.0f ? 1.0f : t);
            const auto o = edge_origin(e);
            mesh.positions.push_back(
                lattice_position(coord, {x + o[0], y + o[1], z + o[2]}, kEdgeAxis[e], t, voxel_size));
            auto lerp = [t](uint8_t p, uint8_t q) {
              return static_cast<uint8_t>(static_cast<float>(p) + t * (static_cast<float>(q) - p) + 0.5f);
            };
            mesh.colours.push_back(Rgb8{lerp(a.r, b.r), lerp(a.g, b.g), lerp(a.b, b.b)});
          }
          mesh.indices.push_back(first_vertex + slots.vertex[slot]);
        }
      }
    }
  }
}

size_t mc_block_triangle_count(const McBlock& block) {
  const McTables& tables = mc_tables();
  size_t n = 0;
  for (const McVoxel& v : block.voxels) n += tables.triangles[v.mc_case].count;
  return n;
}

}  // namespace slamcast::mc
