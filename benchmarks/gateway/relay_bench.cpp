// Relay overhead of slamcast-gateway: N viewers pull batches from a backend directly and through
// the gateway, on loopback, each in its own process (backend: this binary with --serve-backend;
// gateway: the real slamcast-gateway binary; viewers: this process).
//
//   gateway_relay_bench [--viewers 8,32,64] [--rate 100] [--window 4] [--payload-bytes 32768]
//                       [--seconds 3] [--rounds 3]
//
// Each viewer opens one Explore stream on its own connection, sends its hello, then
// BlockRequests (at --rate Hz, or with --window in flight as fast as answers come when --rate is
// 0); the backend answers each with a McBlockBatch carrying a cached payload (the model server's
// compress-once pattern). Direct and relayed runs alternate (the order flips every round), so a
// machine whose load drifts affects both alike. Per viewer count it prints the medians over the
// rounds: answered requests/s and payload MB/s, p50/p99 request-to-batch latency, and the CPU
// time the gateway process spent per relayed request.

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/cli.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/explore.grpc.pb.h"

extern char** environ;

namespace {

namespace rpc = slamcast::rpc;
namespace v1 = slamcast::v1;
using Clock = std::chrono::steady_clock;

double own_cpu_seconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
}

int64_t now_ns() { return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count(); }

// ---------------------------------------------------------------------------------------------
// The backend: Welcome for the hello, one batch with the shared payload per BlockRequest.

class BatchStream : public rpc::ServerBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  BatchStream(grpc::CallbackServerContext* context, const std::string* payload)
      : ServerBidiStream(context, {64, 0}), payload_(payload) {}

 protected:
  void on_message(v1::ExploreRequest& request) override {
    v1::ExploreResponse response;
    if (request.has_hello()) {
      response.mutable_welcome()->set_session_id("bench");
    } else if (request.has_block_request()) {
      auto* batch = response.mutable_blocks();
      batch->set_request_id(request.block_request().request_id());
      batch->mutable_blocks()->set_codec(v1::BLOCK_CODEC_MC_COMPACT);
      batch->mutable_blocks()->set_payload(*payload_);
      batch->mutable_blocks()->set_block_count(request.block_request().max_blocks());
    } else {
      return;
    }
    if (send(std::move(response)) != rpc::SendResult::kQueued) {
      finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "viewer does not read"));
    }
  }

 private:
  const std::string* payload_;
};

class BatchService final : public v1::Explore::CallbackService {
 public:
  explicit BatchService(size_t payload_bytes) : payload_(payload_bytes, '\x5a') {}
  grpc::ServerBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* Stream(grpc::CallbackServerContext* c) override {
    return rpc::start_stream<BatchStream>(c, &payload_).get();
  }

 private:
  const std::string payload_;
};

int serve_backend(int payload_bytes) {
  BatchService service(static_cast<size_t>(payload_bytes));
  rpc::ServerOptions options;
  options.listen = "127.0.0.1:0";
  rpc::ServerRunner server(options);
  server.add_service(&service, v1::Explore::service_full_name());
  server.start();  // prints "listening on"
  server.run_until_signal();
  return 0;
}

// ---------------------------------------------------------------------------------------------
// Child processes

class Child {
 public:
  explicit Child(const std::vector<std::string>& argv) {
    int fds[2];
    if (pipe(fds) != 0) throw std::runtime_error("pipe failed");
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    const int rc = posix_spawn(&pid_, args[0], &actions, nullptr, args.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    if (rc != 0) throw std::runtime_error("cannot start " + argv[0]);
    out_ = fdopen(fds[0], "r");
    char line[512];
    while (std::fgets(line, sizeof line, out_) != nullptr) {
      const std::string text(line);
      if (text.rfind("listening on ", 0) == 0) {
        address_ = text.substr(13, text.find_last_not_of("\r\n") - 12);
        return;
      }
    }
    throw std::runtime_error(argv[0] + " did not start");
  }
  ~Child() {
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    if (out_ != nullptr) fclose(out_);
  }

  const std::string& address() const { return address_; }
  // User + system CPU seconds so far.
  double cpu_seconds() const {
    std::ifstream stat("/proc/" + std::to_string(pid_) + "/stat");
    std::string text((std::istreambuf_iterator<char>(stat)), std::istreambuf_iterator<char>());
    std::istringstream fields(text.substr(text.rfind(')') + 2));
    std::string field;
    double ticks = 0;
    for (int i = 3; i <= 15 && fields >> field; ++i) {
      if (i >= 14) ticks += std::stod(field);  // utime, stime
    }
    return ticks / static_cast<double>(sysconf(_SC_CLK_TCK));
  }

 private:
  pid_t pid_ = -1;
  FILE* out_ = nullptr;
  std::string address_;
};

// ---------------------------------------------------------------------------------------------
// Viewers

class Viewer : public rpc::ClientBidiStream<v1::ExploreRequest, v1::ExploreResponse> {
 public:
  Viewer() : ClientBidiStream({64, 0}) {}

  bool request() {
    v1::ExploreRequest request;
    request.mutable_block_request()->set_request_id(static_cast<uint64_t>(now_ns()));
    request.mutable_block_request()->set_max_blocks(512);
    return send(std::move(request)) == rpc::SendResult::kQueued;
  }

  std::vector<int64_t> take_latencies() {
    std::lock_guard lock(mutex_);
    return std::move(latencies_ns_);
  }
  std::atomic<bool> welcomed{false};
  std::atomic<uint64_t> answered{0};
  std::atomic<uint64_t> payload_bytes{0};
  std::atomic<bool> pipelined{false};

 protected:
  void on_message(v1::ExploreResponse& response) override {
    if (response.has_welcome()) {
      welcomed = true;
      return;
    }
    const int64_t latency = now_ns() - static_cast<int64_t>(response.blocks().request_id());
    {
      std::lock_guard lock(mutex_);
      latencies_ns_.push_back(latency);
    }
    payload_bytes += response.blocks().blocks().payload().size();
    ++answered;
    if (pipelined) request();
  }

 private:
  std::mutex mutex_;
  std::vector<int64_t> latencies_ns_;
};

struct Result {
  double requests_per_second = 0, mb_per_second = 0, p50_ms = 0, p99_ms = 0;
  double gateway_cpu_us_per_request = 0, backend_cpu_us_per_request = 0, viewers_cpu_us_per_request = 0;
};

Result run(const std::string& address, const std::string& token, const Child& backend, const Child* gateway, int viewers,
           double rate,
           int window, double seconds) {
  std::vector<std::unique_ptr<v1::Explore::Stub>> stubs;
  std::vector<std::shared_ptr<Viewer>> clients;
  for (int i = 0; i < viewers; ++i) {
    grpc::ChannelArguments args;
    args.SetInt("slamcast.viewer", i);  // one connection per viewer, as with real clients
    args.SetMaxReceiveMessageSize(64 << 20);
    stubs.push_back(v1::Explore::NewStub(grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args)));
    auto viewer = std::make_shared<Viewer>();
    rpc::add_bearer_token(viewer->context(), token);
    v1::ExploreRequest hello;
    hello.mutable_hello()->set_scene_id("bench");
    viewer->send(std::move(hello));
    auto* stub = stubs.back().get();
    viewer->start([stub](grpc::ClientContext* c, grpc::ClientBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* r) {
      stub->async()->Stream(c, r);
    });
    clients.push_back(viewer);
  }
  for (auto& v : clients) v->request();  // warm-up: one round trip each
  for (auto& v : clients) {
    while (v->answered.load() == 0) {
      if (v->done()) throw std::runtime_error("viewer stream ended: " + v->wait().error_message());
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    v->take_latencies();
    v->answered = 0;
    v->payload_bytes = 0;
  }

  const double gateway_cpu_start = gateway != nullptr ? gateway->cpu_seconds() : 0;
  const double backend_cpu_start = backend.cpu_seconds();
  const double viewers_cpu_start = own_cpu_seconds();
  const auto start = Clock::now();
  const auto end = start + std::chrono::duration<double>(seconds);
  if (rate <= 0) {
    for (auto& v : clients) {
      v->pipelined = true;
      for (int w = 0; w < window; ++w) v->request();
    }
    std::this_thread::sleep_until(end);
    for (auto& v : clients) v->pipelined = false;
  } else {
    const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / rate));
    for (auto tick = start; tick < end; tick += period) {
      std::this_thread::sleep_until(tick);
      for (auto& v : clients) v->request();
    }
  }
  const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // answers in flight still count for latency
  const double gateway_cpu = gateway != nullptr ? gateway->cpu_seconds() - gateway_cpu_start : 0;
  const double backend_cpu = backend.cpu_seconds() - backend_cpu_start;
  const double viewers_cpu = own_cpu_seconds() - viewers_cpu_start;

  std::vector<int64_t> latencies;
  uint64_t answered = 0, bytes = 0;
  for (auto& v : clients) {
    auto l = v->take_latencies();
    latencies.insert(latencies.end(), l.begin(), l.end());
    answered += v->answered.load();
    bytes += v->payload_bytes.load();
    v->cancel();
  }
  for (auto& v : clients) v->wait();
  std::sort(latencies.begin(), latencies.end());
  const auto pct = [&](double p) {
    if (latencies.empty()) return 0.0;
    return 1e-6 * static_cast<double>(latencies[std::min(latencies.size() - 1, static_cast<size_t>(p * latencies.size()))]);
  };
  Result r;
  r.requests_per_second = static_cast<double>(answered) / elapsed;
  r.mb_per_second = static_cast<double>(bytes) / elapsed / 1e6;
  r.p50_ms = pct(0.50);
  r.p99_ms = pct(0.99);
  const auto per_request = [&](double cpu) { return answered == 0 ? 0 : 1e6 * cpu / static_cast<double>(answered); };
  r.gateway_cpu_us_per_request = per_request(gateway_cpu);
  r.backend_cpu_us_per_request = per_request(backend_cpu);
  r.viewers_cpu_us_per_request = per_request(viewers_cpu);
  return r;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  if (v.empty()) return 0;
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

std::vector<int> parse_list(const std::string& text) {
  std::vector<int> out;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) out.push_back(std::stoi(item));
  return out;
}

double load_average() {
  double one = 0;
  std::ifstream("/proc/loadavg") >> one;
  return one;
}

}  // namespace

int main(int argc, char** argv) {
  rpc::CommandLine cli("gateway_relay_bench", "Throughput and latency of viewers through slamcast-gateway vs directly.");
  std::string viewer_list = "8,32,64";
  double rate = 100, seconds = 3;
  int payload_bytes = 32 * 1024, window = 4, rounds = 3;
  bool serve = false;
  std::string gateway_binary = SLAMCAST_GATEWAY_BIN;
  std::string log_level = "warn";
  CLI::App& app = cli.app();
  app.add_option("--viewers", viewer_list, "Comma-separated viewer counts")->capture_default_str();
  app.add_option("--rate", rate, "Requests per second per viewer (0: as fast as answers come)")->capture_default_str();
  app.add_option("--window", window, "Requests in flight per viewer when --rate is 0")->capture_default_str();
  app.add_option("--payload-bytes", payload_bytes, "Batch payload size")->capture_default_str();
  app.add_option("--seconds", seconds, "Measured time per run")->capture_default_str();
  app.add_option("--rounds", rounds, "Direct/gateway pairs per viewer count")->capture_default_str();
  app.add_option("--gateway-binary", gateway_binary, "slamcast-gateway to measure")->capture_default_str();
  app.add_flag("--serve-backend", serve, "Run as the backend process (internal)");
  cli.add_log_level_flag(log_level);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;
  if (serve) return rpc::run_main([&] { return serve_backend(payload_bytes); });

  return rpc::run_main([&] {
    const auto dir = std::filesystem::temp_directory_path() / ("slamcast-relay-bench-" + std::to_string(getpid()));
    std::filesystem::create_directories(dir);
    const std::string secret_file = (dir / "secret").string();
    const std::string secret_text = rpc::TokenSecret::generate();
    std::ofstream(secret_file) << secret_text << "\n";
    const std::string token =
        rpc::mint_token(rpc::TokenSecret(secret_text), rpc::make_claims("bench", rpc::Role::kExplore, std::chrono::hours(1)));

    const std::string self = std::filesystem::read_symlink("/proc/self/exe").string();
    Child backend({self, "--serve-backend", "--payload-bytes", std::to_string(payload_bytes), "--log-level", "warn"});
    Child gateway({gateway_binary, "--listen", "127.0.0.1:0", "--metrics-listen", "", "--model-server",
                   backend.address(), "--reconstruction", "", "--token-secret-file", secret_file,
                   "--max-requests-per-second", "0", "--log-level", "warn"});
    std::filesystem::remove_all(dir);

    std::printf("payload %d bytes, %s, %.0f s per run, %d rounds, %u hardware threads, load average %.1f\n",
                payload_bytes,
                rate > 0 ? (std::to_string(static_cast<int>(rate)) + " Hz per viewer").c_str()
                         : ("saturating, window " + std::to_string(window)).c_str(),
                seconds, rounds, std::thread::hardware_concurrency(), load_average());
    std::printf("| viewers | direct req/s | gateway req/s | throughput overhead | direct MB/s | gateway MB/s | "
                "direct p50 / p99 ms | gateway p50 / p99 ms | added p99 ms | CPU us/request: gateway, backend, viewers "
                "(direct backend, viewers) | load |\n");
    std::printf("|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (int viewers : parse_list(viewer_list)) {
      std::vector<Result> direct, relayed;
      for (int round = 0; round < rounds; ++round) {
        const bool direct_first = round % 2 == 0;
        for (int leg = 0; leg < 2; ++leg) {
          if ((leg == 0) == direct_first) {
            direct.push_back(run(backend.address(), token, backend, nullptr, viewers, rate, window, seconds));
          } else {
            relayed.push_back(run(gateway.address(), token, backend, &gateway, viewers, rate, window, seconds));
          }
        }
      }
      auto med = [](const std::vector<Result>& rs, double Result::*field) {
        std::vector<double> v;
        for (const auto& r : rs) v.push_back(r.*field);
        return median(v);
      };
      const double d_rps = med(direct, &Result::requests_per_second), g_rps = med(relayed, &Result::requests_per_second);
      const double d_p99 = med(direct, &Result::p99_ms), g_p99 = med(relayed, &Result::p99_ms);
      std::printf("| %d | %.0f | %.0f | %.1f%% | %.1f | %.1f | %.2f / %.2f | %.2f / %.2f | %.2f | %.0f, %.0f, %.0f (%.0f, %.0f) | %.1f |\n",
                  viewers, d_rps, g_rps, 100.0 * (1.0 - g_rps / d_rps), med(direct, &Result::mb_per_second),
                  med(relayed, &Result::mb_per_second), med(direct, &Result::p50_ms), d_p99,
                  med(relayed, &Result::p50_ms), g_p99, g_p99 - d_p99, med(relayed, &Result::gateway_cpu_us_per_request),
                  med(relayed, &Result::backend_cpu_us_per_request), med(relayed, &Result::viewers_cpu_us_per_request),
                  med(direct, &Result::backend_cpu_us_per_request), med(direct, &Result::viewers_cpu_us_per_request),
                  load_average());
      std::fflush(stdout);
    }
    return 0;
  });
}
