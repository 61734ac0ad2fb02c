// slamcast fusion against Open3D 0.16's ScalableTSDFVolume on the CPU: the same
// frames (first N of 7scenes-300, decoded before timing), the same poses, voxel
// size, truncation (60 mm) and depth range, both on all cores. Reports frames/s
// of integration (Open3D: Integrate(); slamcast: process() with the given pose,
// i.e. allocation + integration + swap-out bookkeeping) and the Chamfer distance
// between the two surfaces (vertices of Open3D's Marching-Cubes mesh against the
// Marching-Cubes vertices of ours, fusion::surface_points).
//
//   fusion_open3d_bench [--frames 100] [--voxel 0.01,0.005] [--repeat 3]
//
// Open3D integrates in OpenMP regions; with libgomp's default spin-waiting its
// threads burn most of their time in barriers whenever another process shares
// the cores (68 % in libgomp here, 7x slower). The benchmark runs it with
// OMP_WAIT_POLICY=passive unless the caller set a policy (it re-executes itself:
// libgomp reads the variable when it loads).

#include <open3d/camera/PinholeCameraIntrinsic.h>
#include <open3d/geometry/Image.h>
#include <open3d/geometry/PointCloud.h>
#include <open3d/geometry/RGBDImage.h>
#include <open3d/geometry/TriangleMesh.h>
#include <open3d/pipelines/integration/ScalableTSDFVolume.h>
#include <time.h>
#include <unistd.h>

#include <Eigen/Core>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <numeric>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "bench_frames.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/core/timer.h"
#include "slamcast/fusion/pipeline.h"
#include "slamcast/fusion/surface.h"

namespace {

using namespace slamcast;
namespace o3d = open3d;

constexpr float kTruncation = 0.06f;
constexpr float kMaxDepth = 4.0f;

double cpu_seconds() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

std::shared_ptr<o3d::geometry::RGBDImage> to_open3d(const dataset::Frame& f) {
  o3d::geometry::Image depth, color;
  depth.Prepare(f.intrinsics.width, f.intrinsics.height, 1, 2);
  color.Prepare(f.intrinsics.width, f.intrinsics.height, 3, 1);
  auto* d = reinterpret_cast<uint16_t*>(depth.data_.data());
  for (size_t i = 0; i < f.depth.pixel_count(); ++i) {
    const float m = f.depth.data()[i];
    d[i] = m > 0.0f ? static_cast<uint16_t>(m * 1000.0f + 0.5f) : 0;
  }
  std::memcpy(color.data_.data(), f.color.data(), f.color.pixel_count() * 3);
  return o3d::geometry::RGBDImage::CreateFromColorAndDepth(color, depth, 1000.0, kMaxDepth, false);
}

Eigen::Matrix4d world_to_camera(const Pose& p) {
  const Pose inv = p.inverse();
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m(r, c) = inv.rotation(r, c);
  }
  m(0, 3) = inv.translation.x;
  m(1, 3) = inv.translation.y;
  m(2, 3) = inv.translation.z;
  return m;
}

struct Run {
  double wall = 1e300;  // seconds for all frames, best run
  double cpu = 0;       // CPU seconds (all threads) of that run
};

double mean(const std::vector<double>& v) {
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

}  // namespace

int main(int argc, char** argv) {
  if (!std::getenv("OMP_WAIT_POLICY")) {
    setenv("OMP_WAIT_POLICY", "passive", 1);
    execv("/proc/self/exe", argv);
    std::perror("fusion_open3d_bench: re-executing with OMP_WAIT_POLICY=passive");
    return 1;
  }
  size_t count = 100;
  std::vector<float> voxels{0.01f, 0.005f};
  int repeat = 3;
  CLI::App app("Open3D 0.16's ScalableTSDFVolume on the frames, poses and voxel sizes of fusion_bench");
  app.add_option("--frames", count)->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--voxel", voxels, "voxel sizes in metres")
      ->delimiter(',')
      ->capture_default_str()
      ->check(CLI::Range(0.001, 1.0));
  app.add_option("--repeat", repeat, "runs; the best counts")->capture_default_str()->check(CLI::PositiveNumber);
  CLI11_PARSE(app, argc, argv);
  const std::vector<dataset::Frame> frames = fusion::bench::load_frames("7scenes", count);
  const Intrinsics k = frames.at(0).intrinsics;
  std::vector<std::shared_ptr<o3d::geometry::RGBDImage>> images;
  std::vector<Eigen::Matrix4d> extrinsics;
  for (const dataset::Frame& f : frames) {
    images.push_back(to_open3d(f));
    extrinsics.push_back(world_to_camera(*f.ground_truth));
  }
  const o3d::camera::PinholeCameraIntrinsic intrinsic(k.width, k.height, k.fx, k.fy, k.cx, k.cy);
  ThreadPool pool;
  std::printf("fusion_open3d_bench: %zu frames of 7scenes-300 (%dx%d), truncation %.0f mm, depth <= %.1f m, %zu "
              "threads, best of %d, OMP_WAIT_POLICY=%s\n\n",
              frames.size(), k.width, k.height, kTruncation * 1000, kMaxDepth, pool.concurrency(), repeat,
              std::getenv("OMP_WAIT_POLICY"));
  std::printf("%-6s | %10s %10s | %10s %10s | %7s | %10s %10s | %9s %9s %9s\n", "voxel", "o3d fps", "o3d cpu/f",
              "ours fps", "ours cpu/f", "speedup", "o3d verts", "our verts", "o3d->us", "us->o3d", "chamfer");
  for (float voxel : voxels) {
    Run open3d_run, our_run;
    std::shared_ptr<o3d::geometry::TriangleMesh> mesh;
    std::vector<fusion::SurfacePoint> ours;
    // Alternate the two so that both see the same machine load.
    for (int r = 0; r < repeat; ++r) {
      {
        o3d::pipelines::integration::ScalableTSDFVolume volume(voxel, kTruncation,
                                                               o3d::pipelines::integration::TSDFVolumeColorType::RGB8);
        const double c0 = cpu_seconds();
        const Stopwatch sw;
        for (size_t i = 0; i < frames.size(); ++i) volume.Integrate(*images[i], intrinsic, extrinsics[i]);
        const double wall = sw.elapsed_seconds();
        if (wall < open3d_run.wall) open3d_run = {wall, cpu_seconds() - c0};
        if (r == repeat - 1) mesh = volume.ExtractTriangleMesh();
      }
      {
        fusion::FusionOptions o;
        o.voxel_size = voxel;
        o.truncation = kTruncation;
        o.max_depth = kMaxDepth;
        o.thread_pool = &pool;
        fusion::FusionPipeline pipeline(o);
        const double c0 = cpu_seconds();
        const Stopwatch sw;
        for (const dataset::Frame& f : frames) pipeline.process(f, f.ground_truth);
        const double wall = sw.elapsed_seconds();
        if (wall < our_run.wall) our_run = {wall, cpu_seconds() - c0};
        if (r == repeat - 1) ours = fusion::surface_points(pipeline.blocks(), voxel);
      }
    }
    o3d::geometry::PointCloud theirs_cloud, ours_cloud;
    theirs_cloud.points_ = mesh->vertices_;
    for (const fusion::SurfacePoint& p : ours) ours_cloud.points_.emplace_back(p.position.x, p.position.y, p.position.z);
    const double to_ours = mean(theirs_cloud.ComputePointCloudDistance(ours_cloud));
    const double to_theirs = mean(ours_cloud.ComputePointCloudDistance(theirs_cloud));
    const double n = static_cast<double>(frames.size());
    std::printf("%-6.3f | %10.1f %10.2f | %10.1f %10.2f | %6.2fx | %10zu %10zu | %7.2fmm %7.2fmm %7.2fmm\n", voxel,
                n / open3d_run.wall, 1e3 * open3d_run.cpu / n, n / our_run.wall, 1e3 * our_run.cpu / n,
                open3d_run.wall / our_run.wall, theirs_cloud.points_.size(), ours_cloud.points_.size(), 1e3 * to_ours,
                1e3 * to_theirs, 1e3 * 0.5 * (to_ours + to_theirs));
  }
  std::printf("\n(fps: frames per second of wall time; cpu/f: CPU ms of all threads per frame; chamfer: mean of the "
              "two mean nearest-neighbour distances between the vertex sets)\n");
  return 0;
}
