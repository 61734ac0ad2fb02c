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

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "slamcast/bench/batch_load.h"
#include "slamcast/bench/measure.h"
#include "slamcast/bench/process.h"
#include "slamcast/bench/table.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/cli.h"

namespace {

namespace bench = slamcast::bench;
namespace rpc = slamcast::rpc;

struct Result {
  double requests_per_second = 0, mb_per_second = 0, p50_ms = 0, p99_ms = 0;
  double gateway_cpu_us_per_request = 0, backend_cpu_us_per_request = 0, viewers_cpu_us_per_request = 0;
};

// One run of `viewers` viewers against `address` (the backend, or the gateway in front of it).
Result run(const std::string& address, const std::string& token, const bench::ListeningProcess& backend,
           const bench::ListeningProcess* gateway, int viewers, const bench::BatchLoad& load) {
  bench::BatchViewers clients(address, viewers, token);
  const double gateway_cpu_start = gateway != nullptr ? gateway->cpu_seconds() : 0;
  const double backend_cpu_start = backend.cpu_seconds();
  const double viewers_cpu_start = bench::process_cpu_seconds();
  const bench::BatchLoadResult measured = clients.run(load);
  const double gateway_cpu = gateway != nullptr ? gateway->cpu_seconds() - gateway_cpu_start : 0;
  const double backend_cpu = backend.cpu_seconds() - backend_cpu_start;
  const double viewers_cpu = bench::process_cpu_seconds() - viewers_cpu_start;

  Result r;
  r.requests_per_second = measured.requests_per_second();
  r.mb_per_second = measured.payload_mb_per_second();
  r.p50_ms = measured.latency.p50 * 1e3;
  r.p99_ms = measured.latency.p99 * 1e3;
  const auto per_request = [&](double cpu) {
    return measured.answered == 0 ? 0 : 1e6 * cpu / static_cast<double>(measured.answered);
  };
  r.gateway_cpu_us_per_request = per_request(gateway_cpu);
  r.backend_cpu_us_per_request = per_request(backend_cpu);
  r.viewers_cpu_us_per_request = per_request(viewers_cpu);
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  rpc::CommandLine cli("gateway_relay_bench", "Throughput and latency of viewers through slamcast-gateway vs directly.");
  std::vector<int> viewer_counts{8, 32, 64};
  bench::BatchLoad load;
  int payload_bytes = 32 * 1024, rounds = 3;
  bool serve = false;
  std::string gateway_binary = SLAMCAST_GATEWAY_BIN;
  std::string log_level = "warn";
  CLI::App& app = cli.app();
  bench::add_batch_load_options(app, viewer_counts, load, payload_bytes);
  app.add_option("--rounds", rounds, "Direct/gateway pairs per viewer count")->capture_default_str();
  app.add_option("--gateway-binary", gateway_binary, "slamcast-gateway to measure")->capture_default_str();
  app.add_flag("--serve-backend", serve, "Run as the backend process (internal)");
  cli.add_log_level_flag(log_level);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;
  if (serve) {
    return rpc::run_main([&] {
      bench::BatchServer(static_cast<size_t>(payload_bytes), true).run_until_signal();
      return 0;
    });
  }

  return rpc::run_main([&] {
    const auto dir = std::filesystem::temp_directory_path() / ("slamcast-relay-bench-" + std::to_string(getpid()));
    std::filesystem::create_directories(dir);
    const std::string secret_file = (dir / "secret").string();
    const std::string secret_text = rpc::TokenSecret::generate();
    std::ofstream(secret_file) << secret_text << "\n";
    const std::string token =
        rpc::mint_token(rpc::TokenSecret(secret_text), rpc::make_claims("bench", rpc::Role::kExplore, std::chrono::hours(1)));

    const std::string self = std::filesystem::read_symlink("/proc/self/exe").string();
    bench::ListeningProcess backend(
        {self, "--serve-backend", "--payload-bytes", std::to_string(payload_bytes), "--log-level", "warn"});
    bench::ListeningProcess gateway({gateway_binary, "--listen", "127.0.0.1:0", "--metrics-listen", "", "--model-server",
                                     backend.address(), "--reconstruction", "", "--token-secret-file", secret_file,
                                     "--max-requests-per-second", "0", "--log-level", "warn"});
    std::filesystem::remove_all(dir);

    std::printf("payload %d bytes, %s, %.0f s per run, %d rounds, %u hardware threads, load average %.1f\n",
                payload_bytes, load.describe().c_str(), load.seconds, rounds, std::thread::hardware_concurrency(), bench::load_average());
    bench::print_table_header({"viewers", "direct req/s", "gateway req/s", "throughput overhead", "direct MB/s",
                               "gateway MB/s", "direct p50 / p99 ms", "gateway p50 / p99 ms", "added p99 ms",
                               "CPU us/request: gateway, backend, viewers (direct backend, viewers)", "load"});
    for (int viewers : viewer_counts) {
      std::vector<Result> direct, relayed;
      for (int round = 0; round < rounds; ++round) {
        const bool direct_first = round % 2 == 0;
        for (int leg = 0; leg < 2; ++leg) {
          if ((leg == 0) == direct_first) {
            direct.push_back(run(backend.address(), token, backend, nullptr, viewers, load));
          } else {
            relayed.push_back(run(gateway.address(), token, backend, &gateway, viewers, load));
          }
        }
      }
      auto med = [](const std::vector<Result>& rs, double Result::*field) {
        std::vector<double> v;
        for (const auto& r : rs) v.push_back(r.*field);
        return bench::median(v);
      };
      const double d_rps = med(direct, &Result::requests_per_second), g_rps = med(relayed, &Result::requests_per_second);
      const double d_p99 = med(direct, &Result::p99_ms), g_p99 = med(relayed, &Result::p99_ms);
      std::printf(
          "| %d | %.0f | %.0f | %.1f%% | %.1f | %.1f | %.2f / %.2f | %.2f / %.2f | %.2f | %.0f, %.0f, %.0f (%.0f, %.0f) "
          "| %.1f |\n",
          viewers, d_rps, g_rps, 100.0 * (1.0 - g_rps / d_rps), med(direct, &Result::mb_per_second),
          med(relayed, &Result::mb_per_second), med(direct, &Result::p50_ms), d_p99, med(relayed, &Result::p50_ms),
          g_p99, g_p99 - d_p99, med(relayed, &Result::gateway_cpu_us_per_request),
          med(relayed, &Result::backend_cpu_us_per_request), med(relayed, &Result::viewers_cpu_us_per_request),
          med(direct, &Result::backend_cpu_us_per_request), med(direct, &Result::viewers_cpu_us_per_request),
          bench::load_average());
      std::fflush(stdout);
    }
    return 0;
  });
}
