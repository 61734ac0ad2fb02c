// slamcast-explore: an exploration client on the command line. Streams a scene's model until it
// is complete (or a timeout), prints progress, exports PLY / glTF, renders a PNG from a given
// pose, the capture camera's last pose or an overview with the peers drawn as frusta; or, with
// --bench RATE,SIZE, runs the paper's fixed-rate benchmark client and prints bandwidth as CSV.

#include <csignal>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include <grpcpp/create_channel.h>
#include <grpcpp/generic/generic_stub.h>
#include <spdlog/spdlog.h>

#include "slamcast/client/explore_client.h"
#include "slamcast/client/render.h"
#include "slamcast/dataset/image_io.h"
#include "slamcast/explore_bench/bench_client.h"
#include "slamcast/mc/export.h"
#include "slamcast/rpc/cli.h"

namespace {

using namespace slamcast;
using Clock = std::chrono::steady_clock;

// SIGUSR1: disconnect for --pause-for, then resume the session (a scripted network outage).
volatile std::sig_atomic_t g_pause_requested = 0;
extern "C" void on_pause_signal(int) { g_pause_requested = 1; }
// SIGINT / SIGTERM: stop streaming, save --state, leave.
volatile std::sig_atomic_t g_interrupted = 0;
extern "C" void on_interrupt(int) { g_interrupted = 1; }

std::vector<double> parse_numbers(const std::string& text, const std::string& what) {
  std::vector<double> out;
  std::string item;
  std::stringstream in(text);
  while (std::getline(in, item, ',')) {
    try {
      size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used != item.size() && item.find_first_not_of(' ', used) != std::string::npos) throw std::invalid_argument("");
    } catch (const std::exception&) {
      throw_error(ErrorCode::kInvalidArgument, what + ": '" + item + "' is not a number");
    }
  }
  return out;
}

// "tx,ty,tz,qx,qy,qz,qw" (TUM order, camera-to-world).
Pose parse_pose(const std::string& text) {
  const auto v = parse_numbers(text, "--view");
  require(v.size() == 7, ErrorCode::kInvalidArgument, "--view: a pose is tx,ty,tz,qx,qy,qz,qw");
  const double n = std::sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]);
  require(n > 1e-9, ErrorCode::kInvalidArgument, "--view: the quaternion is zero");
  const double x = v[3] / n, y = v[4] / n, z = v[5] / n, w = v[6] / n;
  Pose pose;
  const double r[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - z * w),     2 * (x * z + y * w),
                       2 * (x * y + z * w),     1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                       2 * (x * z - y * w),     2 * (y * z + x * w),     1 - 2 * (x * x + y * y)};
  for (int i = 0; i < 9; ++i) pose.rotation.m[i] = static_cast<float>(r[i]);
  pose.translation = {static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2])};
  return pose;
}

std::string read_token_file(const std::string& path) {
  std::ifstream in(path);
  require(static_cast<bool>(in), ErrorCode::kInvalidArgument, ("cannot read token file " + path).c_str());
  std::string token;
  std::getline(in, token);
  while (!token.empty() && std::isspace(static_cast<unsigned char>(token.back()))) token.pop_back();
  return token;
}

std::string format_bytes(double bytes) {
  char buf[32];
  if (bytes >= 1e6) std::snprintf(buf, sizeof buf, "%.2f MB", bytes / 1e6);
  else std::snprintf(buf, sizeof buf, "%.1f kB", bytes / 1e3);
  return buf;
}

struct Flags {
  std::string target = "127.0.0.1:50051";
  std::string scene;
  std::string token;
  std::string token_file;
  bool tls = false;
  std::string tls_ca;
  std::string tls_server_name;
  std::string name = "slamcast-explore";
  std::string session;
  std::string state;
  std::string codec;
  std::string strategy = "generation";
  std::chrono::milliseconds timeout{std::chrono::minutes(10)};
  std::chrono::milliseconds wait_for_scene{0};
  std::chrono::milliseconds progress_interval{std::chrono::seconds(1)};
  std::string progress_csv;
  std::string summary_json;
  std::string ply;
  std::string glb;
  std::string png;
  std::string view = "overview";
  std::string size = "960x720";
  float fov = 60;
  bool two_sided = false;
  std::string publish_pose;
  std::string measure;
  std::chrono::milliseconds pause_at{0};
  std::chrono::milliseconds pause_for{std::chrono::seconds(3)};
  std::chrono::milliseconds linger{0};
  size_t meshing_threads = 1;
  std::string bench;
  std::chrono::milliseconds bench_duration{std::chrono::seconds(10)};
  size_t bench_viewers = 1;
  std::chrono::milliseconds bench_interval{std::chrono::seconds(1)};
  std::string log_level = "warn";
};

rpc::ChannelOptions channel_options(const Flags& f) {
  rpc::ChannelOptions channel;
  channel.target = f.target;
  channel.tls = f.tls;
  channel.tls_ca_file = f.tls_ca;
  channel.tls_server_name = f.tls_server_name;
  channel.bearer_token = f.token_file.empty() ? f.token : read_token_file(f.token_file);
  return channel;
}

int run_bench(const Flags& f) {
  const auto v = parse_numbers(f.bench, "--bench");
  require(v.size() == 2 && v[0] > 0 && v[1] >= 1 && v[1] <= 1e6, ErrorCode::kInvalidArgument,
          "--bench: RATE,SIZE with RATE > 0 requests/s and SIZE >= 1 blocks");
  explore_bench::BenchOptions options;
  options.channel = channel_options(f);
  options.scene = f.scene;
  options.viewers = f.bench_viewers;
  options.rate_hz = v[0];
  options.max_blocks = static_cast<uint32_t>(v[1]);
  options.duration = f.bench_interval;
  explore_bench::BenchViewers viewers(options);
  std::printf("time_s,viewers,requests,answered,blocks,bytes,bytes_per_s,blocks_per_s,latency_p50_ms,latency_p99_ms,"
              "missed_ticks,errors\n");
  std::fflush(stdout);
  const auto begin = Clock::now();
  while (Clock::now() - begin < f.bench_duration) {
    const explore_bench::BenchResult r = viewers.run(options);
    const double t = std::chrono::duration<double>(Clock::now() - begin).count();
    std::printf("%.3f,%zu,%llu,%llu,%llu,%llu,%.0f,%.0f,%.3f,%.3f,%llu,%llu\n", t, r.viewers,
                static_cast<unsigned long long>(r.requests), static_cast<unsigned long long>(r.answered),
                static_cast<unsigned long long>(r.blocks), static_cast<unsigned long long>(r.bytes),
                r.bytes_per_second(), r.blocks_per_second(), r.latency(0.5) * 1e3, r.latency(0.99) * 1e3,
                static_cast<unsigned long long>(r.missed_ticks), static_cast<unsigned long long>(r.errors));
    std::fflush(stdout);
  }
  return 0;
}

int run_explore(const Flags& f) {
  client::ExploreOptions options;
  options.channel = channel_options(f);
  options.scene = f.scene;
  options.client_name = f.name;
  options.session_id = f.session;
  options.state_file = f.state;
  if (!f.codec.empty()) {
    options.codec = f.codec == "compact" ? codec::CodecId::kMcCompact : codec::codec_from_name(f.codec);
  }
  if (f.strategy == "generation") options.strategy = client::Strategy::kGenerationOrder;
  else if (f.strategy == "visible") options.strategy = client::Strategy::kVisibleFirst;
  else if (f.strategy == "random") options.strategy = client::Strategy::kRandom;
  else throw_error(ErrorCode::kInvalidArgument, "--strategy: generation, visible or random");
  options.meshing_threads = f.meshing_threads;
  options.wait_for_scene = f.wait_for_scene.count() > 0;
  if (options.wait_for_scene) options.start_timeout = f.wait_for_scene;

  // Parse everything that can be wrong before connecting.
  int width = 0, height = 0;
  require(std::sscanf(f.size.c_str(), "%dx%d", &width, &height) == 2 && width > 0 && height > 0 && width <= 8192 &&
              height <= 8192,
          ErrorCode::kInvalidArgument, "--size: WIDTHxHEIGHT, at most 8192x8192");
  const Intrinsics render_camera = client::intrinsics_for(width, height, f.fov);
  std::optional<Pose> fixed_view;
  if (f.view != "overview" && f.view != "capture" && f.view != "behind-capture") fixed_view = parse_pose(f.view);
  std::vector<double> measure_pixels;
  if (!f.measure.empty()) {
    measure_pixels = parse_numbers(f.measure, "--measure");
    require(measure_pixels.size() == 4, ErrorCode::kInvalidArgument, "--measure: U1,V1,U2,V2 (pixels of the --view picture)");
  }
  std::optional<Pose> published;
  const bool orbit = f.publish_pose == "orbit";
  if (!f.publish_pose.empty() && !orbit) published = parse_pose(f.publish_pose);

  std::ofstream csv;
  if (!f.progress_csv.empty()) {
    csv.open(f.progress_csv);
    require(static_cast<bool>(csv), ErrorCode::kInvalidArgument, ("cannot write " + f.progress_csv).c_str());
    csv << "time_s,connected,blocks_received,bytes_received,local_blocks,model_blocks,pending_blocks,request_rate_hz,"
           "request_blocks,backlog_blocks,complete,unix_time\n";
  }

  std::signal(SIGUSR1, on_pause_signal);
  std::signal(SIGINT, on_interrupt);
  std::signal(SIGTERM, on_interrupt);
  client::ExploreClient explorer(options);
  const auto begin = Clock::now();
  explorer.start();
  client::ClientStatus status = explorer.status();
  if (status.fresh_starts > 0) {
    std::fprintf(stderr, "session %s is unknown or expired at the server: started a fresh session %s (full model)\n",
                 f.session.empty() ? "of the state file" : f.session.c_str(), status.session_id.c_str());
  }
  std::fprintf(stderr, "connected to %s, scene %s, session %s%s, %llu blocks in the model\n", f.target.c_str(),
               f.scene.c_str(), status.session_id.c_str(), status.resumed ? " (resumed)" : "",
               static_cast<unsigned long long>(status.model_blocks));
  if (published) explorer.set_pose(*published, render_camera);

  const auto seconds_since = [&](Clock::time_point t) { return std::chrono::duration<double>(t - begin).count(); };
  auto next_progress = begin;
  uint64_t last_bytes = 0;
  auto last_time = begin;
  bool paused = false, pause_done = f.pause_at.count() == 0;
  auto pause_until = begin;
  auto next_orbit = begin;
  // --publish-pose orbit: circle the model at its bounding radius, looking at its centre, so
  // that other viewers see this one move around the scene.
  const auto publish_orbit = [&](Clock::time_point now) {
    const auto bounds = explorer.model().bounds();
    if (!bounds) return;
    const Vec3f centre = (bounds->min + bounds->max) * 0.5f;
    const float radius = std::max(0.3f, norm(bounds->max - bounds->min) * 0.6f);
    const float angle = static_cast<float>(0.3 * seconds_since(now));
    const Vec3f eye = centre + Vec3f{radius * std::sin(angle), -0.4f * radius, -radius * std::cos(angle)};
    explorer.set_pose(client::look_at(eye, centre, Vec3f{0, -1, 0}), render_camera);
  };
  std::optional<double> complete_after;
  for (;;) {
    const auto now = Clock::now();
    status = explorer.status();
    const bool signalled = g_pause_requested != 0;
    if (!paused && (signalled || (!pause_done && now - begin >= f.pause_at))) {
      g_pause_requested = 0;
      std::fprintf(stderr, "[%6.1f s] disconnecting for %.1f s (the session stays resumable)\n", seconds_since(now),
                   f.pause_for.count() / 1e3);
      explorer.pause();
      paused = true;
      pause_done = false;
      pause_until = now + f.pause_for;
    } else if (paused && now >= pause_until) {
      explorer.resume();
      paused = false;
      pause_done = true;
      std::fprintf(stderr, "[%6.1f s] reconnecting with session %s\n", seconds_since(now), status.session_id.c_str());
    }
    if (orbit && now >= next_orbit) {
      publish_orbit(now);
      next_orbit = now + std::chrono::milliseconds(500);
    }
    const bool complete = status.complete && !paused && pause_done;
    if (now >= next_progress || complete) {
      const double dt = std::chrono::duration<double>(now - last_time).count();
      const double bps = dt > 0 ? static_cast<double>(status.bytes_received - last_bytes) / dt : 0;
      const double percent = status.model_blocks > 0 ? 100.0 * status.local_blocks / status.model_blocks : 0.0;
      std::fprintf(stderr, "[%6.1f s] %zu / %llu blocks (%.1f%%), %s received, %s/s, %u blocks x %.0f Hz, %llu pending%s\n",
                   seconds_since(now), status.local_blocks, static_cast<unsigned long long>(status.model_blocks), percent,
                   format_bytes(static_cast<double>(status.bytes_received)).c_str(), format_bytes(bps).c_str(),
                   status.request_blocks, status.request_rate_hz, static_cast<unsigned long long>(status.pending_blocks),
                   status.connected ? (status.capture_active ? ", capture running" : "") : ", disconnected");
      last_bytes = status.bytes_received;
      last_time = now;
      next_progress = now + f.progress_interval;
    }
    if (csv.is_open()) {
      csv << seconds_since(now) << ',' << (status.connected ? 1 : 0) << ',' << status.blocks_received << ','
          << status.bytes_received << ',' << status.local_blocks << ',' << status.model_blocks << ','
          << status.pending_blocks << ',' << status.request_rate_hz << ',' << status.request_blocks << ','
          << status.backlog_blocks << ',' << (complete ? 1 : 0) << ',' << std::fixed
          << std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count()
          << std::defaultfloat << '\n';
    }
    if (complete) {
      complete_after = seconds_since(now);
      break;
    }
    if (now - begin >= f.timeout || g_interrupted) break;
    if (auto failure = explorer.failure()) throw *failure;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  if (csv.is_open()) csv.flush();
  if (g_interrupted) {
    if (!f.state.empty()) explorer.save_state(f.state);
    explorer.stop();
    std::fprintf(stderr, "interrupted%s\n", f.state.empty() ? "" : "; state saved, resume with the same --state");
    return 130;
  }
  // Stay in the scene a while (peers keep seeing this viewer), then export and leave.
  for (const auto linger_end = Clock::now() + f.linger; Clock::now() < linger_end;) {
    if (orbit) publish_orbit(Clock::now());
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  if (!complete_after) {
    std::fprintf(stderr, "timed out after %.1f s before the model was complete; exporting what arrived\n",
                 seconds_since(Clock::now()));
  }

  const client::ModelStore& model = explorer.model();
  const mc::Mesh mesh = model.mesh();
  // The render camera: a given pose, the capture camera's last pose, or an overview.
  const auto capture = explorer.last_capture_camera();
  const auto view_pose = [&]() -> Pose {
    if (fixed_view) return *fixed_view;
    const auto bounds = model.bounds();
    if (f.view == "capture" || f.view == "behind-capture") {
      require(capture.has_value(), ErrorCode::kFailedPrecondition,
              ("--view " + f.view + ": no capture camera was seen (use --view overview or a pose)").c_str());
      if (f.view == "capture" || !bounds) return *capture->pose;
      // Stepped back and up from the capture camera along its own axes, by a third of the model's
      // size: its frustum in the picture, the scene beyond it (walls behind are culled).
      const float step = norm(bounds->max - bounds->min) / 3.0f;
      Pose pose = *capture->pose;
      pose.translation += pose.rotation * Vec3f{0.0f, -0.35f * step, -step};
      return pose;
    }
    require(bounds.has_value(), ErrorCode::kFailedPrecondition, "the model is empty: no overview to look from");
    return client::overview_pose(*bounds, render_camera);
  };
  if (!measure_pixels.empty()) {
    const Pose pose = view_pose();
    const auto m = client::measure(
        model, client::pixel_ray(pose, render_camera, static_cast<float>(measure_pixels[0]), static_cast<float>(measure_pixels[1])),
        client::pixel_ray(pose, render_camera, static_cast<float>(measure_pixels[2]), static_cast<float>(measure_pixels[3])));
    if (m) {
      std::printf("distance %.4f m between (%.4f, %.4f, %.4f) and (%.4f, %.4f, %.4f)\n", m->distance, m->a.position.x,
                  m->a.position.y, m->a.position.z, m->b.position.x, m->b.position.y, m->b.position.z);
    } else {
      std::printf("distance: a picked pixel shows no surface\n");
    }
  }
  if (!f.ply.empty()) mc::write_ply(f.ply, mesh);
  if (!f.glb.empty()) mc::write_glb(f.glb, mesh);
  if (!f.png.empty()) {
    std::vector<client::FrustumMarker> frusta;
    for (const client::Peer& peer : explorer.peers()) {
      if (peer.kind == client::Peer::Kind::kViewer && peer.pose && peer.intrinsics) {
        frusta.push_back({*peer.pose, *peer.intrinsics, 0.3f, Rgb8{250, 200, 40}});
      }
    }
    const Pose pose = view_pose();
    if (capture && capture->intrinsics && f.view != "capture") {  // not when looking through it
      frusta.push_back({*capture->pose, *capture->intrinsics, 0.3f, Rgb8{230, 40, 40}});
    }
    client::RenderOptions render_options;
    render_options.cull_back_faces = !f.two_sided;
    dataset::write_color_png(f.png, client::render(mesh, pose, render_camera, frusta, render_options));
  }
  status = explorer.status();
  if (!f.state.empty()) explorer.save_state(f.state);
  explorer.stop();
  const double total = seconds_since(Clock::now());
  std::fprintf(stderr, "%s: %zu blocks, %llu received in %llu batches, %s, %llu connection(s), session %s\n",
               complete_after ? "complete" : "incomplete", status.local_blocks,
               static_cast<unsigned long long>(status.blocks_received), static_cast<unsigned long long>(status.batches),
               format_bytes(static_cast<double>(status.bytes_received)).c_str(),
               static_cast<unsigned long long>(status.connects), status.session_id.c_str());
  if (!f.summary_json.empty()) {
    std::ofstream out(f.summary_json);
    out << "{\"scene\": \"" << f.scene << "\", \"session_id\": \"" << status.session_id << "\", \"name\": \"" << f.name
        << "\", \"complete\": " << (complete_after ? "true" : "false") << ", \"seconds_to_complete\": "
        << (complete_after ? std::to_string(*complete_after) : "null") << ", \"seconds\": " << total
        << ", \"local_blocks\": " << status.local_blocks << ", \"blocks_received\": " << status.blocks_received
        << ", \"removals_received\": " << status.removals_received << ", \"bytes_received\": " << status.bytes_received
        << ", \"batches\": " << status.batches << ", \"connects\": " << status.connects
        << ", \"triangles\": " << mesh.triangle_count() << "}\n";
  }
  return complete_after ? 0 : 3;
}

// gRPC 1.51 runs callback-API calls on a process-wide queue that goes away with the last channel
// that used it; when that happens while the queue's thread still finishes a call (the benchmark
// viewers end all at once), the process aborts at exit. A channel that made one callback call
// and is never destroyed keeps the queue for the life of the process.
void hold_callback_queue() {
  static auto* channel = new std::shared_ptr<grpc::Channel>(
      grpc::CreateChannel("127.0.0.1:1", grpc::InsecureChannelCredentials()));
  static auto* stub = new grpc::GenericStub(*channel);
  static auto* context = new grpc::ClientContext;
  static grpc::Slice empty("");
  static auto* request = new grpc::ByteBuffer(&empty, 1);
  static auto* response = new grpc::ByteBuffer;
  context->set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(1));
  stub->UnaryCall(context, "/keep/Alive", {}, request, response, [](grpc::Status) {});
}

}  // namespace

int main(int argc, char** argv) {
  hold_callback_queue();
  rpc::CommandLine cli("slamcast-explore",
                       "Explores a slamcast scene: streams its model until complete, prints progress, exports PLY / glTF "
                       "and renders a PNG; --bench RATE,SIZE runs the paper's fixed-rate benchmark client instead.\n"
                       "Exit codes: 0 complete, 1 error, 2 usage, 3 timed out before the model was complete.");
  Flags f;
  auto& app = cli.app();
  app.add_option("--target", f.target, "Gateway or model server, HOST:PORT")->capture_default_str();
  app.add_option("--scene", f.scene, "Scene id")->required();
  app.add_option("--token", f.token, "Bearer token (slamcast-token, role explore)");
  app.add_option("--token-file", f.token_file, "File holding the bearer token");
  app.add_flag("--tls", f.tls, "Connect with TLS");
  app.add_option("--tls-ca", f.tls_ca, "CA certificates (PEM) for TLS; default: the system's roots");
  app.add_option("--tls-server-name", f.tls_server_name, "Name to check the server certificate against");
  app.add_option("--name", f.name, "Client name shown to other viewers")->capture_default_str();
  app.add_option("--session", f.session, "Resume this session id");
  app.add_option("--state", f.state,
                 "Viewer state file: resume its session and model when it exists; written at the end and on SIGINT/SIGTERM");
  app.add_option("--codec", f.codec, "MC codec to ask for: compact or mc-zstd (default: the server's)");
  app.add_option("--strategy", f.strategy, "Request strategy: generation, visible or random")->capture_default_str();
  cli.add_duration_option("--timeout", f.timeout, "Give up waiting for the complete model after this long");
  cli.add_duration_option("--wait-for-scene", f.wait_for_scene,
                          "Wait this long for a capture to create the scene (default: fail at once when it is unknown)");
  cli.add_duration_option("--progress-interval", f.progress_interval, "Progress lines on stderr this often");
  app.add_option("--progress-csv", f.progress_csv, "Write progress (bandwidth, completeness) every 100 ms as CSV");
  app.add_option("--summary-json", f.summary_json, "Write a summary of the run as JSON");
  app.add_option("--ply", f.ply, "Export the mesh as binary PLY");
  app.add_option("--glb", f.glb, "Export the mesh as binary glTF (.glb)");
  app.add_option("--png", f.png, "Render the model to a PNG");
  app.add_option("--view", f.view,
                 "Render pose: overview, capture (the capture camera's last pose), behind-capture (stepped back from "
                 "it) or tx,ty,tz,qx,qy,qz,qw")
      ->capture_default_str();
  app.add_option("--size", f.size, "Render size WIDTHxHEIGHT")->capture_default_str();
  app.add_option("--fov", f.fov, "Render horizontal field of view, degrees")->capture_default_str();
  app.add_flag("--two-sided", f.two_sided,
               "Also draw surfaces seen from behind (default: culled, so that overviews look into rooms)");
  app.add_option("--measure", f.measure,
                 "U1,V1,U2,V2: print the distance between the surface points seen at two pixels of the --view picture");
  app.add_option("--publish-pose", f.publish_pose,
                 "Own pose shown to other viewers: tx,ty,tz,qx,qy,qz,qw, or orbit (circle the model)");
  cli.add_duration_option("--linger", f.linger, "Stay connected this long after the model is complete");
  cli.add_duration_option("--pause-at", f.pause_at, "Disconnect after this long (0 = never), then resume the session");
  cli.add_duration_option("--pause-for", f.pause_for, "How long to stay disconnected (after --pause-at or SIGUSR1)");
  app.add_option("--meshing-threads", f.meshing_threads, "Meshing threads")->capture_default_str();
  app.add_option("--bench", f.bench, "RATE,SIZE: request SIZE blocks RATE times a second, discard them, print CSV");
  cli.add_duration_option("--bench-duration", f.bench_duration, "How long --bench runs");
  cli.add_duration_option("--bench-interval", f.bench_interval, "One CSV row per interval");
  app.add_option("--bench-viewers", f.bench_viewers, "Concurrent benchmark viewers")->capture_default_str();
  cli.add_log_level_flag(f.log_level);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;
  return rpc::run_main([&] { return f.bench.empty() ? run_explore(f) : run_bench(f); });
}
