// End to end through the gateway, as scripts/demo.sh runs it: slamcast-model-server,
// slamcast-reconstruction and slamcast-gateway as processes on loopback, slamcast-capture playing
// a short slice (the synthetic scene, or 7scenes-300 when the data are there), two
// slamcast-explore viewers of which one disconnects mid-stream and resumes. Both must end with
// exactly the model server's model (their PLY exports equal, byte for byte, the server's model
// meshed the same way), and the picture must show it.

#include <gtest/gtest.h>

#include <csignal>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include <grpcpp/create_channel.h>

#include "slamcast/client/model_store.h"
#include "slamcast/client/render.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/dataset/image_io.h"
#include "slamcast/mc/export.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/v1/admin.grpc.pb.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

using namespace std::chrono_literals;

// A server binary started with --listen/--metrics-listen on free ports.
class ServerProcess {
 public:
  ServerProcess(const std::string& binary, std::vector<std::string> args)
      : process_(command(binary, std::move(args))) {
    const auto line = process_.wait_for_line("listening on ", 60s);
    if (!line) throw std::runtime_error(binary + " did not start: " + process_.output());
    address_ = *line;
  }
  const std::string& address() const { return address_; }
  Subprocess& process() { return process_; }

 private:
  static std::vector<std::string> command(const std::string& binary, std::vector<std::string> args) {
    std::vector<std::string> argv = {binary, "--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0",
                                     "--log-level", "warn"};
    argv.insert(argv.end(), args.begin(), args.end());
    return argv;
  }
  Subprocess process_;
  std::string address_;
};

std::string file_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// The server's MC model (Admin.ExportScene on the model server itself), meshed as a viewer does.
mc::Mesh server_mesh(const std::string& model_server, const std::string& scene, size_t* blocks) {
  auto channel = grpc::CreateChannel(model_server, grpc::InsecureChannelCredentials());
  auto stub = v1::Admin::NewStub(channel);
  grpc::ClientContext context;
  v1::ExportSceneRequest request;
  request.set_scene_id(scene);
  request.set_kind(v1::BLOCK_KIND_MC);
  auto reader = stub->ExportScene(&context, request);
  v1::BlockBatch batch;
  std::vector<BlockKey> keys;
  std::vector<McBlock> values;
  while (reader->Read(&batch)) {
    const auto decoded = codec::decode_mc_batch(
        std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(batch.payload().data()), batch.payload().size()),
        codec::DecodeLimits{1 << 20});
    keys.insert(keys.end(), decoded.keys.begin(), decoded.keys.end());
    values.insert(values.end(), decoded.blocks.begin(), decoded.blocks.end());
  }
  const auto status = reader->Finish();
  if (!status.ok()) throw std::runtime_error("ExportScene: " + status.error_message());
  v1::GetSceneRequest info_request;
  info_request.set_scene_id(scene);
  v1::SceneInfo info;
  grpc::ClientContext info_context;
  if (!stub->GetScene(&info_context, info_request, &info).ok()) throw std::runtime_error("GetScene failed");
  client::ModelStore store(info.voxel_size());
  store.apply(keys, values, {});
  *blocks = store.block_count();
  return store.mesh();
}

TEST(EndToEnd, CaptureThroughTheGatewayReachesTwoViewersBitExact) {
  TempDir dir;
  const std::string secret = rpc::TokenSecret::generate();
  const std::string secret_file = dir.write("secret", secret);
  const rpc::TokenSecret token_secret(secret);
  const std::string scene = "e2e";
  const std::string capture_token =
      dir.write("capture.token", rpc::mint_token(token_secret, rpc::make_claims(scene, rpc::Role::kCapture, 1h)));
  const std::string explore_token =
      dir.write("explore.token", rpc::mint_token(token_secret, rpc::make_claims(scene, rpc::Role::kExplore, 1h)));

  ServerProcess model_server(SLAMCAST_MODEL_SERVER_BIN, {"--model-data-dir", dir.path() + "/model"});
  ServerProcess reconstruction(SLAMCAST_RECONSTRUCTION_BIN, {"--model-server", model_server.address(), "--device", "cpu"});
  ServerProcess gateway(SLAMCAST_GATEWAY_BIN, {"--model-server", model_server.address(), "--reconstruction",
                                               reconstruction.address(), "--token-secret-file", secret_file});

  auto viewer = [&](const std::string& name, std::vector<std::string> extra) {
    std::vector<std::string> argv = {SLAMCAST_EXPLORE_BIN, "--target", gateway.address(), "--token-file", explore_token,
                                     "--scene", scene, "--name", name, "--wait-for-scene", "60s", "--timeout", "150s",
                                     "--progress-interval", "5s", "--ply", dir.path() + "/" + name + ".ply",
                                     "--summary-json", dir.path() + "/" + name + ".json"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return std::make_unique<Subprocess>(argv);
  };
  auto a = viewer("a", {"--png", dir.path() + "/view.png", "--size", "320x240", "--view", "capture"});
  // B leaves a second into the stream for a second and resumes its session.
  auto b = viewer("b", {"--pause-at", "1s", "--pause-for", "1s", "--publish-pose", "orbit", "--linger", "1s"});

  std::vector<std::string> capture = {SLAMCAST_CAPTURE_BIN, "--target", gateway.address(), "--token-file", capture_token,
                                      "--scene", scene, "--rate", "0", "-q"};
  const char* data = std::getenv("SLAMCAST_DATA_DIR");
  const std::filesystem::path seven_scenes = std::filesystem::path(data ? data : SLAMCAST_SOURCE_DIR "/../shared/data") / "7scenes-300";
  if (std::filesystem::exists(seven_scenes)) {
    capture.insert(capture.begin() + 1, seven_scenes.string());
    capture.insert(capture.end(), {"--count", "30", "--stride", "3"});
  } else {
    capture.insert(capture.end(), {"--synthetic", "--frames", "30"});
  }
  const CommandResult played = run_command(capture);
  ASSERT_EQ(played.exit_code, 0) << played.out;
  EXPECT_NE(played.out.find("frames sent"), std::string::npos) << played.out;

  ASSERT_EQ(a->wait(120s), 0);
  ASSERT_EQ(b->wait(120s), 0);

  size_t blocks = 0;
  const mc::Mesh mesh = server_mesh(model_server.address(), scene, &blocks);
  ASSERT_GT(blocks, 100u);
  std::ostringstream expected;
  mc::write_ply(expected, mesh);
  EXPECT_TRUE(file_text(dir.path() + "/a.ply") == expected.str()) << "viewer A's model differs from the server's";
  EXPECT_TRUE(file_text(dir.path() + "/b.ply") == expected.str()) << "viewer B's model differs from the server's";
  const std::string summary_b = file_text(dir.path() + "/b.json");
  const auto connects_at = summary_b.find("\"connects\": ");
  ASSERT_NE(connects_at, std::string::npos) << summary_b;
  EXPECT_GE(std::stoi(summary_b.substr(connects_at + 12)), 2) << summary_b;  // it left and came back
  EXPECT_NE(summary_b.find("\"local_blocks\": " + std::to_string(blocks)), std::string::npos) << summary_b;

  const dataset::ColorImage image = dataset::read_color_image(dir.path() + "/view.png");
  size_t drawn = 0;
  for (const Rgb8& p : image.pixels()) drawn += p == client::RenderOptions{}.background ? 0 : 1;
  EXPECT_GT(drawn, image.pixel_count() / 10) << "the picture is (nearly) blank";
}

}  // namespace
}  // namespace slamcast::test
