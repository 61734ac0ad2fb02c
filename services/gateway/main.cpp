// slamcast-gateway: the public, stateless endpoint of slamcast. Authenticates viewers and
// capture devices by bearer token and relays their Explore and Capture streams to the model
// server and reconstruction replicas that own their scenes (see slamcast/gateway/gateway.h).

#include <chrono>
#include <memory>
#include <optional>
#include <string>

#include "slamcast/core/error.h"
#include "slamcast/gateway/gateway.h"
#include "slamcast/rpc/cli.h"
#include "slamcast/rpc/metrics.h"
#include "slamcast/rpc/server.h"

int main(int argc, char** argv) {
  namespace rpc = slamcast::rpc;
  rpc::CommandLine cli("slamcast-gateway",
                       "Authenticates viewers and capture devices and relays their streams to the model server "
                       "and reconstruction replicas that own their scenes.");
  rpc::ServerFlags flags;
  flags.server.listen = "0.0.0.0:50051";
  flags.metrics_listen = "0.0.0.0:9101";
  cli.add_server_flags(flags);
  slamcast::gateway::GatewayOptions options;
  options.model_server = "127.0.0.1:50052";
  options.reconstruction = "127.0.0.1:50053";
  std::string token_secret_file;
  CLI::App& app = cli.app();
  app.add_option("--model-server", options.model_server,
                 "Model-server replicas for Explore streams: HOST:PORT[,HOST:PORT...] or dns:///NAME:PORT (every "
                 "address of the name, e.g. a headless service); empty: none")
      ->capture_default_str();
  app.add_option("--reconstruction", options.reconstruction,
                 "Reconstruction replicas for Capture streams, same syntax; empty: none")
      ->capture_default_str();
  cli.add_duration_option("--resolve-interval", options.resolve_interval, "How often dns:/// names are resolved again");
  options.model_server_tls.add_to(app, "--model-server", "model servers");
  options.reconstruction_tls.add_to(app, "--reconstruction", "reconstruction replicas");
  app.add_option("--token-secret-file", token_secret_file,
                 "File with the HMAC secret of the bearer tokens (slamcast-token --new-secret); required");
  app.add_option("--max-requests-per-second", options.max_requests_per_second,
                 "Client messages per second and stream after the hello (token bucket, one second of burst); "
                 "over it the stream ends with RESOURCE_EXHAUSTED; 0: no limit")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

  return rpc::run_main([&] {
    if (token_secret_file.empty()) {
      throw slamcast::Error(slamcast::ErrorCode::kInvalidArgument,
                            "--token-secret-file is required: the gateway authenticates every stream");
    }
    options.token_secret = std::make_shared<const rpc::TokenSecret>(rpc::TokenSecret::from_file(token_secret_file));
    options.max_message_bytes = flags.server.max_message_bytes;
    options.tls_reload_interval = flags.server.tls_reload_interval;

    rpc::Metrics metrics;
    slamcast::gateway::Gateway gateway(options, metrics);
    std::optional<rpc::MetricsExposer> exposer;
    if (!flags.metrics_listen.empty()) exposer.emplace(flags.metrics_listen, metrics.registry());
    rpc::ServerRunner server(flags.server, &metrics);
    gateway.add_to(server);
    server.start();
    gateway.report_health(server);
    server.run_until_signal();
    return 0;
  });
}
