// Tracking accuracy and CPU time on 7scenes-300 (or the noisy synthetic room):
//   fusion_tracking_bench [--source 7scenes|synthetic] [--frames N] [--voxel V] [--threads T]
//                         [--every K] [--iterations N] [--min-step S] [--fx F] [--depth-scale S]
//                         [--consistency K | --pairs K]
// By default it tracks every frame from the first provided pose and prints,
// against the provided poses and without any alignment: the camera-position
// error of every K-th frame, the worst frame, ATE (RMSE), rotation error (RMS,
// worst) and the wall ms per frame of raycast + ICP.
// --consistency K asks whether the provided poses fit the depth: two models are
// fused at the provided poses; every K-th frame one of them tracks the frame,
// and the other (which has not seen the frame) is raycast at the provided and at
// the tracked pose, and the frame's depth is compared with both model depths.
// --pairs K: frame-to-frame, a model of frame i - 1 alone at its provided pose
// tracks frame i for every K-th i: does the motion between provided poses match
// the depth? --iterations, --min-step, --fx, --depth-scale: sensitivity checks
// (ICP iterations per level, the update below which a level stops, focal
// length, a factor on all depths).

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "bench_frames.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/dataset/trajectory.h"
#include "slamcast/fusion/pipeline.h"

namespace slamcast::fusion::bench {
namespace {

struct Args {
  std::string source = "7scenes";
  size_t frames = 300;
  float voxel = 0.01f;
  size_t threads = 0;
  size_t every = 10;
  size_t consistency = 0;
  size_t pairs = 0;
  int iterations = 0;
  float min_step = 0;
  float fx = 0;
  float depth_scale = 1;
};

// Exits (through CLI11) on --help and on bad or unknown options.
Args parse(int argc, char** argv) {
  Args a;
  CLI::App app("Tracking accuracy against the provided poses and CPU time of raycast + ICP");
  app.add_option("--source", a.source)->capture_default_str()->check(CLI::IsMember({"7scenes", "synthetic"}));
  app.add_option("--frames", a.frames)->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--voxel", a.voxel, "metres")->capture_default_str()->check(CLI::Range(0.001, 1.0));
  app.add_option("--threads", a.threads, "0: all cores")->capture_default_str();
  app.add_option("--every", a.every, "print every K-th frame")->capture_default_str()->check(CLI::PositiveNumber);
  auto* consistency = app.add_option("--consistency", a.consistency, "do the provided poses fit the depth");
  app.add_option("--pairs", a.pairs, "frame-to-frame tracking of every K-th frame")->excludes(consistency);
  app.add_option("--iterations", a.iterations, "ICP iterations per level (0: the defaults)");
  app.add_option("--min-step", a.min_step, "a level stops below this update, radians and metres (0: the defaults)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--fx", a.fx, "focal length in pixels (0: the dataset's)");
  app.add_option("--depth-scale", a.depth_scale, "a factor on all depths")->capture_default_str();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    std::exit(app.exit(e));
  }
  return a;
}

// Against the nearest rotation of the reference: the 7-Scenes rotations are
// ~1e-4 away from orthonormal, which alone reads as a 1 degree error.
double rotation_error_deg(const Pose& estimate, const Pose& reference) {
  const auto q = dataset::quaternion_from_rotation(reference.rotation);
  const Mat3f r = dataset::rotation_from_quaternion(q[0], q[1], q[2], q[3]);
  return dataset::rotation_angle(estimate.rotation * r.transposed()) * 180.0 / M_PI;
}

struct DepthFit {
  double rms_mm = 0;     // of depth - model depth over pixels within 10 cm
  size_t pixels = 0;
  double within_1cm = 0;  // fraction of those pixels
};

DepthFit depth_fit(const FusionPipeline& model, const dataset::Frame& f, const Pose& pose) {
  const RaycastImage r = model.raycast(pose, f.intrinsics);
  double sq = 0;
  size_t close = 0;
  DepthFit fit;
  for (int y = 0; y < f.depth.height(); ++y) {
    for (int x = 0; x < f.depth.width(); ++x) {
      const float d = f.depth(x, y), m = r.depth(x, y);
      if (!(d > 0.0f && m > 0.0f)) continue;
      const double e = d - m;
      if (std::abs(e) > 0.1) continue;
      sq += e * e;
      ++fit.pixels;
      close += std::abs(e) < 0.01;
    }
  }
  const double n = static_cast<double>(std::max<size_t>(1, fit.pixels));
  fit.rms_mm = 1000 * std::sqrt(sq / n);
  fit.within_1cm = static_cast<double>(close) / n;
  return fit;
}

void consistency(const std::vector<dataset::Frame>& frames, const FusionOptions& o, size_t every) {
  FusionPipeline model(o), tracker(o);
  for (size_t i = 0; i < frames.size(); ++i) {
    const Pose& provided = *frames[i].ground_truth;
    if (i > 0 && i % every == 0) {
      const FrameResult r = tracker.process(frames[i], std::nullopt);
      const DepthFit a = depth_fit(model, frames[i], provided), b = depth_fit(model, frames[i], r.pose);
      std::printf("frame %3zu: at the provided pose RMS %4.1f mm, %3.0f%% within 1 cm | tracked %4.1f mm away: RMS %4.1f mm, "
                  "%3.0f%% within 1 cm\n",
                  i, a.rms_mm, 100 * a.within_1cm, 1000 * norm(r.pose.translation - provided.translation), b.rms_mm,
                  100 * b.within_1cm);
      std::fflush(stdout);
    } else {
      tracker.process(frames[i], provided);
    }
    model.process(frames[i], provided);
  }
}

void pairs(const std::vector<dataset::Frame>& frames, const FusionOptions& o, size_t every) {
  std::vector<std::pair<double, size_t>> errors;
  for (size_t i = 1; i < frames.size(); i += every) {
    FusionPipeline p(o);
    p.process(frames[i - 1], frames[i - 1].ground_truth);
    const FrameResult r = p.process(frames[i], std::nullopt);
    const Pose& a = *frames[i - 1].ground_truth;
    const Pose& b = *frames[i].ground_truth;
    const double e = norm(r.pose.translation - b.translation);
    errors.emplace_back(e, i);
    std::printf("frame %3zu: provided motion %4.1f mm %4.2f deg, tracked from frame %zu ends %4.1f mm %4.2f deg from the "
                "provided pose\n",
                i, 1000 * norm(b.translation - a.translation), rotation_error_deg(a, b), i - 1, 1000 * e,
                rotation_error_deg(r.pose, b));
    std::fflush(stdout);
  }
  std::sort(errors.begin(), errors.end());
  if (!errors.empty()) {
    std::printf("\nmedian %.1f mm, worst %.1f mm at frame %zu\n", 1000 * errors[errors.size() / 2].first,
                1000 * errors.back().first, errors.back().second);
  }
}

void track(const std::vector<dataset::Frame>& frames, const FusionOptions& o, size_t every) {
  FusionPipeline pipeline(o);
  std::vector<Pose> estimate, reference;
  double worst = 0, worst_rotation = 0, rotation_sq = 0, track_ms = 0, iterations = 0;
  size_t worst_frame = 0, lost = 0;
  for (size_t i = 0; i < frames.size(); ++i) {
    const FrameResult r = pipeline.process(frames[i], i == 0 ? frames[i].ground_truth : std::nullopt);
    const Pose& provided = *frames[i].ground_truth;
    estimate.push_back(r.pose);
    reference.push_back(provided);
    lost += r.tracking == TrackingState::kLost;
    const double e = norm(r.pose.translation - provided.translation);
    const double re = i == 0 ? 0.0 : rotation_error_deg(r.pose, provided);
    if (e > worst) worst = e, worst_frame = i;
    worst_rotation = std::max(worst_rotation, re);
    rotation_sq += re * re;
    if (i > 0) {
      track_ms += r.timings.raycast_ms + r.timings.icp_ms;
      iterations += r.icp.iterations;
    }
    if (i % every == 0 || i + 1 == frames.size()) {
      std::printf("frame %3zu: %5.1f mm %5.2f deg  (%s, %d iterations, inliers %.2f, residual %.1f mm)\n", i, 1000 * e, re,
                  std::string(to_string(r.tracking)).c_str(), r.icp.iterations, r.icp.inlier_ratio,
                  1000 * r.icp.residual);
      std::fflush(stdout);
    }
  }
  const size_t n = frames.size();
  const auto ate = dataset::absolute_trajectory_error(estimate, reference, dataset::TrajectoryAlignment::kNone);
  const auto aligned = dataset::absolute_trajectory_error(estimate, reference, dataset::TrajectoryAlignment::kRigid);
  std::printf("\nworst %.1f mm at frame %zu; ATE %.1f mm (rigidly aligned %.1f mm); rotation RMS %.2f deg, worst %.2f "
              "deg; %zu lost\n",
              1000 * worst, worst_frame, 1000 * ate.rmse, 1000 * aligned.rmse, std::sqrt(rotation_sq / n), worst_rotation,
              lost);
  const double tracked = static_cast<double>(std::max<size_t>(1, n - 1));
  std::printf("raycast + ICP: %.1f ms per tracked frame (wall); %.2f ICP iterations per tracked frame\n",
              track_ms / tracked, iterations / tracked);
}

}  // namespace
}  // namespace slamcast::fusion::bench

int main(int argc, char** argv) {
  using namespace slamcast;
  using namespace slamcast::fusion;
  using namespace slamcast::fusion::bench;
  const Args args = parse(argc, argv);
  std::unique_ptr<ThreadPool> pool;
  if (args.threads > 0) pool = std::make_unique<ThreadPool>(args.threads);
  std::vector<dataset::Frame> frames = load_frames(args.source, args.frames);
  for (dataset::Frame& f : frames) {
    if (args.fx > 0) f.intrinsics.fx = f.intrinsics.fy = args.fx;
    if (args.depth_scale != 1) {
      for (float& d : f.depth.pixels()) d *= args.depth_scale;
    }
  }
  FusionOptions o;
  o.voxel_size = args.voxel;
  o.pool_blocks = 1u << 18;
  o.max_depth = 4.0f;
  o.thread_pool = pool.get();
  if (args.iterations > 0) {
    for (int& it : o.tracking.iterations) it = args.iterations;
  }
  if (args.min_step > 0) o.tracking.min_rotation_step = o.tracking.min_translation_step = args.min_step;
  const Intrinsics& k = frames.at(0).intrinsics;
  std::printf("fusion_tracking_bench: %s, %zu frames, voxel %.0f mm, fx %.1f fy %.1f cx %.1f cy %.1f, depth x %.3f\n\n",
              args.source.c_str(), frames.size(), args.voxel * 1000, k.fx, k.fy, k.cx, k.cy, args.depth_scale);
  if (args.consistency) {
    consistency(frames, o, args.consistency);
  } else if (args.pairs) {
    pairs(frames, o, args.pairs);
  } else {
    track(frames, o, args.every);
  }
  return 0;
}
