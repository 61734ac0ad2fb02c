// slamcast-capture: plays a TUM, 7-Scenes or ICL-NUIM folder (or the synthetic generator) to a
// gateway or reconstruction service as a capture device would, with a progress bar.

#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>

#include <fmt/format.h>

#include "slamcast/capture/player.h"
#include "slamcast/core/error.h"
#include "slamcast/rpc/cli.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/status.h"

namespace {

const char* tracking_name(slamcast::v1::TrackingState state) {
  switch (state) {
    case slamcast::v1::TRACKING_STATE_TRACKING: return "tracking";
    case slamcast::v1::TRACKING_STATE_PROVIDED: return "poses given";
    case slamcast::v1::TRACKING_STATE_LOST: return "LOST";
    default: return "starting";
  }
}

std::string trim(std::string text) {
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r' || text.back() == ' ')) text.pop_back();
  return text;
}

}  // namespace

int main(int argc, char** argv) {
  namespace capture = slamcast::capture;
  namespace rpc = slamcast::rpc;
  rpc::CommandLine cli("slamcast-capture",
                       "Plays an RGB-D dataset folder (TUM, 7-Scenes, ICL-NUIM) or the synthetic scene to a gateway or "
                       "reconstruction service, as a capture device would.");
  std::string dataset_path;
  bool synthetic = false;
  size_t synthetic_frames = 300;
  bool synthetic_noise = false;
  rpc::ChannelOptions channel;
  channel.target = "127.0.0.1:50051";
  std::string token_file;
  capture::PlayOptions play;
  slamcast::dataset::DatasetOptions slice;
  size_t count = 0;
  capture::FeedOptions feed_options;
  std::string colour_codec = "jpeg";
  bool no_colour = false;
  bool quiet = false;
  std::string log_level = "warn";

  CLI::App& app = cli.app();
  app.add_option("dataset", dataset_path, "Dataset folder (TUM, 7-Scenes or ICL-NUIM layout)")->check(CLI::ExistingDirectory);
  app.add_flag("--synthetic", synthetic, "Play the built-in synthetic room instead of a folder");
  app.add_option("--frames", synthetic_frames, "Frames of the synthetic sequence")->capture_default_str();
  app.add_flag("--noise", synthetic_noise, "Synthetic depth with Kinect-like noise and holes");
  app.add_option("--target", channel.target, "Gateway or reconstruction service, HOST:PORT")->capture_default_str();
  app.add_option("--token", channel.bearer_token, "Bearer token (capture role) for a gateway");
  app.add_option("--token-file", token_file, "File holding the bearer token")->check(CLI::ExistingFile);
  app.add_flag("--tls", channel.tls, "Connect with TLS");
  app.add_option("--tls-ca", channel.tls_ca_file, "PEM roots for --tls (default: the system's)")->check(CLI::ExistingFile);
  app.add_option("--tls-server-name", channel.tls_server_name, "Name checked against the server certificate");
  app.add_option("--scene", play.scene_id, "Scene id to build")->capture_default_str();
  app.add_option("--device-name", play.device_name, "Name of this capture device, shown to viewers")->capture_default_str();
  app.add_option("--rate", play.rate, "Frames per second; 0: as fast as the service accepts (no drops)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_flag("--poses,!--no-poses", play.send_poses,
               "Send the ground-truth poses and fuse at them (--no-poses: the service tracks the camera)")
      ->capture_default_str();
  app.add_option("--first", slice.first, "First frame of the folder")->capture_default_str();
  app.add_option("--stride", slice.stride, "Play every n-th frame")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--count", count, "Frames to play at most (0: all)")->capture_default_str();
  app.add_option("--voxel-size", play.voxel_size, "Voxel size in metres (0: the service's default)")->capture_default_str();
  app.add_option("--truncation", play.truncation, "TSDF truncation in metres (0: the service's default)")
      ->capture_default_str();
  app.add_option("--colour-codec", colour_codec, "Colour encoding of frames that are not JPEG files: jpeg or raw")
      ->check(CLI::IsMember({"jpeg", "raw"}))
      ->capture_default_str();
  app.add_option("--jpeg-quality", feed_options.jpeg_quality, "JPEG quality (1-100)")
      ->check(CLI::Range(1, 100))
      ->capture_default_str();
  app.add_flag("--no-colour", no_colour, "Send depth only");
  app.add_flag("--answer-textures", play.answer_texture_requests,
               "Answer viewers' texture requests with the frame sent last (else the service answers them)");
  app.add_option("--window", play.window, "Frames in flight at --rate 0 (0: what the service allows)")
      ->capture_default_str();
  cli.add_duration_option("--complete-timeout", play.complete_timeout,
                          "How long the service may take after the last frame to deliver every block");
  app.add_flag("-q,--quiet", quiet, "No progress bar");
  cli.add_log_level_flag(log_level);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

  return rpc::run_main([&]() -> int {
    if (synthetic == !dataset_path.empty()) {
      throw slamcast::Error(slamcast::ErrorCode::kInvalidArgument, "give a dataset folder or --synthetic (not both)");
    }
    if (!token_file.empty()) {
      std::ifstream in(token_file);
      std::stringstream text;
      text << in.rdbuf();
      channel.bearer_token = trim(text.str());
    }
    feed_options.colour_codec = slamcast::codec::colour_codec_from_name(colour_codec);
    feed_options.send_colour = !no_colour;
    std::unique_ptr<capture::FrameFeed> feed;
    if (synthetic) {
      slamcast::dataset::SyntheticOptions options;
      options.frames = synthetic_frames;
      options.render.min_depth = 0.2f;
      options.render.max_depth = 5.0f;
      if (synthetic_noise) options.render.noise = slamcast::dataset::DepthNoise::kinect();
      feed = capture::synthetic_feed(options, feed_options);
    } else {
      if (count != 0) slice.count = count;
      feed = capture::open_dataset_feed(dataset_path, slice, feed_options);
    }
    if (play.send_poses && !feed->has_poses()) {
      throw slamcast::Error(slamcast::ErrorCode::kInvalidArgument,
                            "the sequence lacks ground-truth poses for some frames: use --no-poses");
    }
    const size_t total = feed->size();
    const bool bar = !quiet && isatty(STDERR_FILENO);
    auto progress = [&](const capture::Progress& p) {
      if (quiet) return;
      const double fps = p.seconds > 0 ? static_cast<double>(p.acknowledged) / p.seconds : 0.0;
      const int width = 30;
      const int filled = total ? static_cast<int>(width * p.acknowledged / total) : width;
      const std::string line =
          fmt::format("[{}{}] {}/{} frames  {:.1f} fps  fused {}  dropped {}  rejected {}  {}  {} blocks{}",
                      std::string(filled, '='), std::string(width - filled, ' '), p.acknowledged, total, fps, p.fused,
                      p.dropped, p.rejected, tracking_name(p.tracking), p.model_blocks,
                      p.ending ? "  delivering last blocks..." : "");
      if (bar) {
        std::fprintf(stderr, "\r%s\033[K", line.c_str());
      } else if (static_cast<int>(p.seconds) != static_cast<int>(p.seconds - 0.05)) {
        std::fprintf(stderr, "%s\n", line.c_str());  // about once a second when not on a terminal
      }
    };
    const capture::PlayResult result = capture::play(*feed, rpc::make_channel(channel), play, progress);
    if (bar) std::fprintf(stderr, "\n");
    for (const auto& ack : result.rejections) {
      std::fprintf(stderr, "frame %llu rejected: %s\n", static_cast<unsigned long long>(ack.sequence()),
                   ack.error().message().c_str());
    }
    if (!result.status.ok()) {
      std::fprintf(stderr, "slamcast-capture: the capture failed: %s (%s)\n", result.status.error_message().c_str(),
                   slamcast::to_string(rpc::to_error_code(result.status.error_code())).data());
      return 1;
    }
    if (!result.complete) {
      std::fprintf(stderr, "slamcast-capture: the service ended the capture without confirming the model\n");
      return 1;
    }
    const auto& p = result.progress;
    const auto& c = *result.complete;
    std::printf(
        "session %s on %s: %llu frames sent, %llu fused, %llu dropped, %llu rejected, %llu tracking lost in %.1f s "
        "(%.1f fps); %llu blocks (%.2f MB) delivered to the model server %.1f s after the last frame\n",
        result.accepted.session_id().c_str(), result.accepted.backend().c_str(),
        static_cast<unsigned long long>(p.sent), static_cast<unsigned long long>(c.frames_fused()),
        static_cast<unsigned long long>(c.frames_dropped()), static_cast<unsigned long long>(p.rejected),
        static_cast<unsigned long long>(p.tracking_lost), result.seconds_to_end,
        result.seconds_to_end > 0 ? static_cast<double>(p.sent) / result.seconds_to_end : 0.0,
        static_cast<unsigned long long>(c.blocks_sent()), static_cast<double>(c.bytes_sent()) / 1e6,
        result.seconds_to_complete - result.seconds_to_end);
    return 0;
  });
}
