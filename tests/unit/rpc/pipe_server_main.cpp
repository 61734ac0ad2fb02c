// A small slamcast server on the rpc library, as every service main looks: flags from the
// command line or SLAMCAST_* variables, metrics endpoint, gRPC server with health and
// reflection, drain on SIGTERM. The rpc tests run it as a child process.

#include <iostream>
#include <optional>

#include "pipe_service.h"
#include "slamcast/rpc/cli.h"
#include "slamcast/rpc/metrics.h"
#include "slamcast/rpc/server.h"

int main(int argc, char** argv) {
  slamcast::rpc::CommandLine cli("rpc_test_server", "Serves slamcast.test.Pipe for the rpc tests.");
  slamcast::rpc::ServerFlags flags;
  flags.server.listen = "127.0.0.1:0";
  flags.metrics_listen = "127.0.0.1:0";
  cli.add_server_flags(flags);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

  return slamcast::rpc::run_main([&] {
    slamcast::rpc::Metrics metrics;
    slamcast::test::PipeService service;
    service.streams_counter = &metrics.counter("slamcast_test_streams_total", "Pipe streams opened");
    std::optional<slamcast::rpc::MetricsExposer> exposer;
    if (!flags.metrics_listen.empty()) exposer.emplace(flags.metrics_listen, metrics.registry());

    slamcast::rpc::ServerRunner server(flags.server, &metrics);  // TLS reload and identity counters
    server.add_service(&service, slamcast::test::Pipe::service_full_name());
    server.add_drain_hook([&] {
      service.streams.finish_all(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down"));
    });
    server.start();
    const int signo = server.run_until_signal();
    std::cout << "stopped after signal " << signo << std::endl;
    return 0;
  });
}
