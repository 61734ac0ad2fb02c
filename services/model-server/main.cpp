// slamcast-model-server: keeps the models of scenes and serves their viewers (see
// services/model-server/README.md and docs/services.md).

#include "slamcast/model_server/config.h"
#include "slamcast/model_server/server.h"

int main(int argc, char** argv) {
  slamcast::rpc::CommandLine cli("slamcast-model-server",
                                 "Keeps the models of scenes and serves them to viewers (Ingest, Explore, Admin).");
  slamcast::model_server::ServerConfig config;
  slamcast::model_server::add_flags(cli, config);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

  return slamcast::rpc::run_main([&] {
    slamcast::model_server::ModelServer server(config);
    server.start();
    server.run_until_signal();
    return 0;
  });
}
