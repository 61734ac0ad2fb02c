// slamcast-reconstruction: fuses the RGB-D frames of capture devices into voxel-block models
// and streams finished blocks to the model server (see services/reconstruction/README.md and
// docs/services.md).

#include "slamcast/reconstruction/config.h"
#include "slamcast/reconstruction/server.h"

int main(int argc, char** argv) {
  slamcast::rpc::CommandLine cli("slamcast-reconstruction",
                                 "Fuses capture devices' RGB-D frames (Capture) into voxel-block models on the GPU or "
                                 "the CPU and streams their blocks to the model server (Ingest).");
  slamcast::reconstruction::ReconstructionConfig config;
  slamcast::reconstruction::add_flags(cli, config);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

  return slamcast::rpc::run_main([&] {
    slamcast::reconstruction::ReconstructionServer server(config);
    server.start();
    server.run_until_signal();
    return 0;
  });
}
