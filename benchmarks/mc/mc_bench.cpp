// Marching-Cubes benchmark: per-core throughput of TSDF->MC conversion, MC-index meshing (the
// viewer's job), interpolated meshing and the point LoDs, building the mesh blocks of the whole
// model, and the approximation error of the MC-index mesh against the interpolated one.
//
//   mc_bench [--source synthetic|7scenes[:DIR]|batches:FILE] [--voxel M] [--cache DIR]
//
// Times are thread CPU time, so other load on the machine skews them less than wall time.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <iostream>
#include <string>
#include <vector>

#include "block_source.h"
#include "slamcast/core/error.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/mc/convert.h"
#include "slamcast/mc/lod.h"
#include "slamcast/mc/mesh.h"
#include "slamcast/mc/mesh_blocks.h"

using namespace slamcast;

namespace {

double thread_seconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// Seconds per run of fn: the best of five rounds of at least min_seconds / 5 of thread CPU
// time each, so that other load on the machine (caches, shared cores) skews it less.
template <class F>
double time_per_run(F&& fn, double min_seconds = 0.5) {
  fn();  // warm up
  double best = 1e30;
  for (int round = 0; round < 5; ++round) {
    int runs = 0;
    const double start = thread_seconds();
    do {
      fn();
      ++runs;
    } while (thread_seconds() - start < min_seconds / 5);
    best = std::min(best, (thread_seconds() - start) / runs);
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string source = bench::default_seven_scenes_dir().empty() ? "synthetic" : "7scenes";
    bench::SourceOptions opt;
    opt.cache_dir = std::filesystem::path(SLAMCAST_BINARY_DIR) / "bench-cache";
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      auto next = [&]() -> std::string {
        if (i + 1 >= argc) throw Error(ErrorCode::kInvalidArgument, a + " needs a value");
        return argv[++i];
      };
      if (a == "--source")
        source = next();
      else if (a == "--voxel")
        opt.voxel_size = std::stof(next());
      else if (a == "--cache")
        opt.cache_dir = next();
      else
        throw Error(ErrorCode::kInvalidArgument, "unknown option " + a);
    }
    const bench::BlockModel model = bench::load_block_model(source, opt);
    const float vs = model.voxel_size;
    std::vector<BlockKey> keys;
    for (const auto& [k, b] : model.tsdf) keys.push_back(k);
    std::sort(keys.begin(), keys.end());
    auto lookup = [&](BlockKey k) -> const TsdfBlock* {
      auto it = model.tsdf.find(k);
      return it == model.tsdf.end() ? nullptr : &it->second;
    };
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
    std::printf("| step | blocks/s | us per surface block | other |\n|---|---:|---:|---|\n");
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
