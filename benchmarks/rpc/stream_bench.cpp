// The cost of libs/rpc's bounded callback streams in the model server's pattern: viewers send
// BlockRequests on an Explore stream at a fixed rate and get one McBlockBatch back per request,
// whose payload is a cached byte string (compress-once), all on loopback in one process.
//
//   rpc_stream_bench [--viewers 1,8,32,64] [--rate 100] [--payload-bytes 131072] [--seconds 3]
//
// Prints one row per viewer count: requests answered per second, p50/p99/max latency from
// sending a request to receiving its batch, payload MB/s, and process CPU time (client and
// server together) per request. --rate 0 instead runs each viewer as fast as it can with
// --window requests in flight (throughput).

#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "slamcast/bench/batch_load.h"
#include "slamcast/bench/measure.h"
#include "slamcast/bench/table.h"
#include "slamcast/rpc/cli.h"

namespace bench = slamcast::bench;
namespace rpc = slamcast::rpc;

int main(int argc, char** argv) {
  rpc::CommandLine cli("rpc_stream_bench", "Request/batch round trips over libs/rpc streams on loopback.");
  std::vector<int> viewer_counts{1, 8, 32, 64};
  bench::BatchLoad load;
  int payload_bytes = 128 * 1024;
  std::string log_level = "warn";
  bench::add_batch_load_options(cli.app(), viewer_counts, load, payload_bytes);
  cli.add_log_level_flag(log_level);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

  return rpc::run_main([&] {
    bench::BatchServer server(static_cast<size_t>(payload_bytes), false);
    std::printf("payload %d bytes, %s, %.0f s per row, %u hardware threads\n", payload_bytes, load.describe().c_str(),
                load.seconds, std::thread::hardware_concurrency());
    bench::print_table_header({"viewers", "requests/s", "p50 ms", "p99 ms", "max ms", "payload MB/s", "CPU us/request"});
    for (int viewers : viewer_counts) {
      bench::BatchViewers clients(server.address(), viewers);
      const double cpu_start = bench::process_cpu_seconds();
      const bench::BatchLoadResult r = clients.run(load);
      const double cpu = bench::process_cpu_seconds() - cpu_start;
      std::printf("| %d | %.0f | %.2f | %.2f | %.2f | %.1f | %.1f |\n", viewers, r.requests_per_second(),
                  r.latency.p50 * 1e3, r.latency.p99 * 1e3, r.latency.max * 1e3, r.payload_mb_per_second(),
                  r.answered == 0 ? 0 : 1e6 * cpu / static_cast<double>(r.answered));
      std::fflush(stdout);
    }
    return 0;
  });
}
