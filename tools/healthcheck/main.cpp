// slamcast-healthcheck: asks a server's grpc.health.v1.Health/Check and exits 0 when the answer
// is SERVING, 1 otherwise (with the reason on stderr) — the probe of the Docker images.
//
//   slamcast-healthcheck --address 127.0.0.1:50051 [--service slamcast.v1.Explore] [--timeout 2s]
//                        [--tls [--tls-ca ca.pem] [--tls-server-name NAME]
//                         [--tls-cert client.pem --tls-key client.key]]

#include <chrono>
#include <iostream>
#include <string>

#include <grpcpp/client_context.h>

#include "grpc/health/v1/health.grpc.pb.h"
#include "slamcast/core/error.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/cli.h"

namespace {

namespace rpc = slamcast::rpc;
using grpc::health::v1::HealthCheckResponse;

const char* status_name(HealthCheckResponse::ServingStatus status) {
  switch (status) {
    case HealthCheckResponse::SERVING: return "SERVING";
    case HealthCheckResponse::NOT_SERVING: return "NOT_SERVING";
    case HealthCheckResponse::SERVICE_UNKNOWN: return "SERVICE_UNKNOWN";
    default: return "UNKNOWN";
  }
}

}  // namespace

int main(int argc, char** argv) {
  rpc::CommandLine cli("slamcast-healthcheck",
                       "Exits 0 when the server at --address answers grpc.health.v1.Health/Check with SERVING.");
  rpc::ChannelOptions channel;
  std::string service;
  std::chrono::milliseconds timeout = std::chrono::seconds(2);
  std::string log_level = "warn";
  CLI::App& app = cli.app();
  app.add_option("--address", channel.target, "HOST:PORT of the server")->required();
  app.add_option("--service", service, "Service to ask about (e.g. slamcast.v1.Explore); empty: the whole server")
      ->capture_default_str();
  cli.add_duration_option("--timeout", timeout, "How long to wait for the answer, connecting included");
  app.add_flag("--tls", channel.tls, "Connect with TLS");
  app.add_option("--tls-ca", channel.tls_ca_file, "PEM roots to verify the server with (default: the system's)")
      ->check(CLI::ExistingFile);
  app.add_option("--tls-server-name", channel.tls_server_name,
                 "Name to check the server certificate against instead of the address's host");
  // Servers started with --tls-client-ca answer only clients with a certificate of that CA.
  app.add_option("--tls-cert", channel.tls_cert_file, "PEM client certificate to present (mutual TLS)")
      ->check(CLI::ExistingFile);
  app.add_option("--tls-key", channel.tls_key_file, "PEM private key of --tls-cert")->check(CLI::ExistingFile);
  cli.add_log_level_flag(log_level);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

  return rpc::run_main([&] {
    if (!channel.tls && (!channel.tls_ca_file.empty() || !channel.tls_server_name.empty() ||
                         !channel.tls_cert_file.empty() || !channel.tls_key_file.empty())) {
      throw slamcast::Error(slamcast::ErrorCode::kInvalidArgument,
                            "--tls-ca, --tls-server-name, --tls-cert and --tls-key need --tls");
    }
    if (channel.tls_cert_file.empty() != channel.tls_key_file.empty()) {
      throw slamcast::Error(slamcast::ErrorCode::kInvalidArgument, "--tls-cert and --tls-key go together");
    }
    channel.tls_reload_interval = std::chrono::milliseconds(0);  // one call: the files are read once
    const std::string what = channel.target + (service.empty() ? "" : " (service " + service + ")");
    auto stub = grpc::health::v1::Health::NewStub(rpc::make_channel(channel));
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + timeout);
    context.set_wait_for_ready(true);  // a server still starting gets the whole timeout
    grpc::health::v1::HealthCheckRequest request;
    request.set_service(service);
    HealthCheckResponse response;
    const grpc::Status status = stub->Check(&context, request, &response);
    if (!status.ok()) {
      if (status.error_code() == grpc::StatusCode::NOT_FOUND) {
        std::cerr << "slamcast-healthcheck: " << what << ": the server does not know this service" << std::endl;
      } else if (status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED) {
        std::cerr << "slamcast-healthcheck: " << what << ": no answer within " << rpc::format_duration(timeout)
                  << " (not reachable?)" << std::endl;
      } else {
        std::cerr << "slamcast-healthcheck: " << what << ": health check failed (code "
                  << static_cast<int>(status.error_code()) << "): " << status.error_message() << std::endl;
      }
      return 1;
    }
    if (response.status() != HealthCheckResponse::SERVING) {
      std::cerr << "slamcast-healthcheck: " << what << ": " << status_name(response.status()) << std::endl;
      return 1;
    }
    std::cout << what << ": SERVING" << std::endl;
    return 0;
  });
}
