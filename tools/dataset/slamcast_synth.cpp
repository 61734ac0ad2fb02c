// slamcast-synth: renders the synthetic test room along its camera path and
// writes it in the TUM RGB-D layout (rgb/, depth/, rgb.txt, depth.txt,
// groundtruth.txt, intrinsics.txt) plus surface.ply, the true surface.
//
//   slamcast-synth --out /tmp/room --frames 300 --noise

#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>

#include "slamcast/core/error.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/core/timer.h"
#include "slamcast/dataset/tum_writer.h"

int main(int argc, char** argv) {
  using namespace slamcast::dataset;
  CLI::App app{"Writes the synthetic room sequence with exact ground truth in the TUM RGB-D layout"};
  std::string out;
  SyntheticOptions options;
  SyntheticWriteOptions write;
  int width = 640, height = 480;
  float fx = 0, fy = 0, cx = -1, cy = -1;
  bool noise = false;
  float dropout = 0.01f;
  uint64_t seed = 1;
  size_t threads = 0;
  auto flag = [&](CLI::Option* o, const char* env) { o->envname(env); };
  flag(app.add_option("--out", out, "output folder (must not hold a dataset)")->required(), "SLAMCAST_OUT");
  flag(app.add_option("--frames", options.frames, "number of frames")->capture_default_str(), "SLAMCAST_FRAMES");
  flag(app.add_option("--fps", options.fps, "frame rate")->capture_default_str(), "SLAMCAST_FPS");
  flag(app.add_option("--speed", options.path.speed, "camera speed, m/s")->capture_default_str(), "SLAMCAST_SPEED");
  flag(app.add_option("--width", width, "image width")->capture_default_str(), "SLAMCAST_WIDTH");
  flag(app.add_option("--height", height, "image height")->capture_default_str(), "SLAMCAST_HEIGHT");
  flag(app.add_option("--fx", fx, "focal length x (default 525 * width / 640)"), "SLAMCAST_FX");
  flag(app.add_option("--fy", fy, "focal length y, negative for ICL-NUIM style (default fx)"), "SLAMCAST_FY");
  flag(app.add_option("--cx", cx, "principal point x (default (width - 1) / 2)"), "SLAMCAST_CX");
  flag(app.add_option("--cy", cy, "principal point y (default (height - 1) / 2)"), "SLAMCAST_CY");
  flag(app.add_flag("--noise", noise, "Kinect-like depth noise, disparity quantisation and holes"), "SLAMCAST_NOISE");
  flag(app.add_option("--dropout", dropout, "random depth dropout probability with --noise")->capture_default_str(),
       "SLAMCAST_DROPOUT");
  flag(app.add_option("--seed", seed, "noise seed")->capture_default_str(), "SLAMCAST_SEED");
  flag(app.add_option("--depth-scale", write.depth_scale, "depth PNG units per metre")->capture_default_str(),
       "SLAMCAST_DEPTH_SCALE");
  flag(app.add_option("--max-depth", options.render.max_depth, "sensor range, metres (0 beyond)"),
       "SLAMCAST_MAX_DEPTH");
  flag(app.add_option("--surface-spacing", write.surface_spacing, "spacing of surface.ply samples, m (0: none)")
           ->capture_default_str(),
       "SLAMCAST_SURFACE_SPACING");
  flag(app.add_option("--threads", threads, "worker threads (0: all cores)")->capture_default_str(),
       "SLAMCAST_THREADS");
  CLI11_PARSE(app, argc, argv);

  try {
    if (fx == 0) fx = 525.0f * static_cast<float>(width) / 640.0f;
    if (fy == 0) fy = fx;
    if (cx < 0) cx = 0.5f * static_cast<float>(width - 1);
    if (cy < 0) cy = 0.5f * static_cast<float>(height - 1);
    options.render.intrinsics = {width, height, fx, fy, cx, cy};
    if (noise) {
      options.render.noise = DepthNoise::kinect(seed);
      options.render.noise.dropout_probability = dropout;
    }
    slamcast::ThreadPool pool(threads);
    const SyntheticSequence sequence(options);
    const slamcast::Stopwatch clock;
    write_synthetic_sequence(out, sequence, write, pool);
    std::printf("wrote %zu frames (%dx%d) to %s in %.1f s\n", sequence.size(), width, height, out.c_str(),
                clock.elapsed_seconds());
  } catch (const slamcast::Error& e) {
    std::fprintf(stderr, "slamcast-synth: %s (%s)\n", e.what(), std::string(slamcast::to_string(e.code())).c_str());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "slamcast-synth: %s\n", e.what());
    return 1;
  }
  return 0;
}
