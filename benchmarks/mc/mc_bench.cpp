// Marching-Cubes benchmark: per-core throughput of TSDF->MC conversion, MC-index meshing (the
// viewer's job), interpolated meshing and the point LoDs, building the mesh blocks of the whole
// model, and the approximation error of the MC-index mesh against the interpolated one.
//
//   mc_bench [--source synthetic|7scenes[:DIR]|batches:FILE] [--voxel M] [--frames N] [--frame-step N]
//            [--cache DIR]
//
// Times are thread CPU time, so other load on the machine skews them less than wall time.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "slamcast/bench/block_source.h"
#include "slamcast/bench/measure.h"
#include "slamcast/bench/table.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/mc/convert.h"
#include "slamcast/mc/lod.h"
#include "slamcast/mc/mesh.h"
#include "slamcast/mc/mesh_blocks.h"

using namespace slamcast;
using bench::time_per_run;

int main(int argc, char** argv) {
  try {
    CLI::App app("Per-core throughput of Marching-Cubes conversion, meshing and LoDs");
    bench::BlockSourceFlags source;
    source.add_to(app);
    CLI11_PARSE(app, argc, argv);

    const bench::BlockModel model = source.load();
    const float vs = model.voxel_size;
    const std::vector<BlockKey> keys = model.sorted_keys();
    auto lookup = [&](BlockKey k) { return model.find(k); };
    std::vector<mc::TsdfNeighbourhood> hoods;
    for (BlockKey k : keys) hoods.push_back(mc::gather_neighbourhood(k, lookup));
    const size_t n = keys.size();

    std::vector<McBlock> blocks(n);
    const double convert_s = time_per_run([&] {
      for (size_t i = 0; i < n; ++i) mc::convert_block(hoods[i], blocks[i]);
    });
    size_t surface = 0, triangles = 0;
    for (const McBlock& b : blocks) {
      surface += b.empty() ? 0 : 1;
      triangles += mc::mc_block_triangle_count(b);
    }

    mc::Mesh mesh;
    const double mesh_s = time_per_run([&] {
      mesh.clear();
      for (size_t i = 0; i < n; ++i) mc::append_mc_block_mesh(keys[i], blocks[i], vs, mesh);
    });
    mc::Mesh interpolated;
    const double interp_s = time_per_run([&] {
      interpolated.clear();
      for (size_t i = 0; i < n; ++i) mc::append_tsdf_block_mesh(keys[i], hoods[i], vs, interpolated);
    });
    double lod_s[mc::kLodLevels];
    size_t lod_points[mc::kLodLevels];
    for (int level = 0; level < mc::kLodLevels; ++level) {
      mc::PointCloud points;
      lod_s[level] = time_per_run([&] {
        points.clear();
        for (size_t i = 0; i < n; ++i) mc::append_lod_points(keys[i], blocks[i], vs, level, points);
      });
      lod_points[level] = points.size();
    }
    // The whole model into mesh blocks of 15^3 voxel blocks, meshed on one thread.
    ThreadPool one(1);
    size_t mesh_blocks = 0;
    const double grid_s = time_per_run(
        [&] {
          mc::MeshBlockMap map(vs);
          for (size_t i = 0; i < n; ++i) map.update(keys[i], blocks[i]);
          map.rebuild(one);
          mesh_blocks = map.mesh_blocks().size();
        },
        1.0);

    // Approximation error: the index mesh and the interpolated mesh share topology vertex by
    // vertex (same cases, same order), so compare corresponding vertices.
    double sum = 0, worst = 0;
    for (size_t i = 0; i < mesh.vertex_count(); ++i) {
      const double d = norm(mesh.positions[i] - interpolated.positions[i]) / vs;
      sum += d;
      worst = std::max(worst, d);
    }

    std::printf("source: %s, voxel %.1f mm\n", model.description.c_str(), vs * 1000);
    std::printf("blocks %zu, with surface %zu, triangles %zu, mesh blocks (15^3) %zu\n\n", n, surface, triangles,
                mesh_blocks);
    // Rates are over all blocks of the model; "per surface block" divides the same time by the
    // blocks that have a surface (empty blocks cost next to nothing).
    bench::print_table_header({"step", "blocks/s", "us per surface block", "other"}, "lrrl");
    std::printf("| TSDF->MC conversion | %.0fk | %.2f us | |\n", n / convert_s / 1e3, convert_s / surface * 1e6);
    std::printf("| MC-index meshing | %.0fk | %.2f us | %.1f M triangles/s |\n", n / mesh_s / 1e3,
                mesh_s / surface * 1e6, triangles / mesh_s / 1e6);
    std::printf("| interpolated meshing (TSDF) | %.0fk | %.2f us | |\n", n / interp_s / 1e3, interp_s / surface * 1e6);
    for (int level = 0; level < mc::kLodLevels; ++level) {
      std::printf("| LoD %d points (%d voxels each) | %.0fk | %.2f us | %zu points |\n", level, 1 << (3 * level),
                  n / lod_s[level] / 1e3, lod_s[level] / surface * 1e6, lod_points[level]);
    }
    std::printf("| mesh blocks, whole model | %.0fk | %.2f us | %.0f ms in all |\n", n / grid_s / 1e3,
                grid_s / surface * 1e6, grid_s * 1e3);
    std::printf("\nMC-index vs interpolated vertices: mean %.3f, max %.3f voxels (%zu vertices)\n",
                sum / mesh.vertex_count(), worst, mesh.vertex_count());
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "mc_bench: " << e.what() << "\n";
    return 1;
  }
}
