// The binaries: slamcast-capture plays the synthetic scene and a dataset folder, reports
// failures with a non-zero exit; slamcast-reconstruction serves as a child process and drains
// on SIGTERM, and reaches a model server that requires its client certificate (mutual TLS) with
// its token.

#include <gtest/gtest.h>

#include <signal.h>

#include "fixture.h"

namespace slamcast::test {
namespace {

// argv as one /bin/sh command line (single-quoted words).
std::string shell_command(const std::vector<std::string>& argv) {
  std::string line;
  for (const std::string& word : argv) {
    std::string quoted = "'";
    for (char c : word) quoted += c == '\'' ? std::string("'\\''") : std::string(1, c);
    line += (line.empty() ? "" : " ") + quoted + "'";
  }
  return line;
}

class CaptureCli : public ::testing::Test {
 protected:
  void SetUp() override {
    model_server_ = std::make_unique<model_server::ModelServer>(test_config());
    model_server_->start();
    reconstruction_ = std::make_unique<reconstruction::ReconstructionServer>(
        reconstruction_config(model_server_->port(), reports_));
    reconstruction_->start();
    target_ = "127.0.0.1:" + std::to_string(reconstruction_->port());
  }

  Reports reports_;
  std::unique_ptr<model_server::ModelServer> model_server_;
  std::unique_ptr<reconstruction::ReconstructionServer> reconstruction_;
  std::string target_;
};

TEST_F(CaptureCli, PlaysTheSyntheticScene) {
  const CommandResult run = run_command({SLAMCAST_CAPTURE_BINARY, "--synthetic", "--frames", "15", "--target", target_,
                                         "--scene", "synthetic", "--rate", "0", "--quiet"});
  ASSERT_EQ(run.exit_code, 0) << run.out;
  EXPECT_NE(run.out.find("15 frames sent, 15 fused, 0 dropped"), std::string::npos) << run.out;
  EXPECT_GT(model_server_blocks(*model_server_, "synthetic").size(), 100u);
}

TEST_F(CaptureCli, PlaysADatasetSliceWithTracking) {
  ASSERT_TRUE(std::filesystem::exists(seven_scenes())) << "no " << seven_scenes() << " (the 7-Scenes test data; set SLAMCAST_DATA_DIR, CI has it)";
  const CommandResult run =
      run_command({SLAMCAST_CAPTURE_BINARY, seven_scenes().string(), "--count", "10", "--target", target_, "--scene",
                   "tracked", "--rate", "0", "--no-poses", "--quiet"});
  ASSERT_EQ(run.exit_code, 0) << run.out;
  EXPECT_NE(run.out.find("10 frames sent"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("0 tracking lost"), std::string::npos) << run.out;
}

TEST_F(CaptureCli, FailuresExitNonZero) {
  const auto unreachable = run_command({SLAMCAST_CAPTURE_BINARY, "--synthetic", "--frames", "2", "--target",
                                        "127.0.0.1:" + std::to_string(free_port()), "--quiet"});
  EXPECT_NE(unreachable.exit_code, 0);
  const auto bad_scene = run_command(
      {SLAMCAST_CAPTURE_BINARY, "--synthetic", "--frames", "2", "--target", target_, "--scene", "no spaces", "--quiet"});
  EXPECT_NE(bad_scene.exit_code, 0);
  const auto no_source = run_command({SLAMCAST_CAPTURE_BINARY, "--target", target_});
  EXPECT_NE(no_source.exit_code, 0);
  const auto missing = run_command({SLAMCAST_CAPTURE_BINARY, "/nonexistent/folder"});
  EXPECT_NE(missing.exit_code, 0);
  const auto help = run_command({SLAMCAST_CAPTURE_BINARY, "--help"});
  EXPECT_EQ(help.exit_code, 0);
  for (const char* flag : {"--synthetic", "--target", "--token-file", "--rate", "--no-poses", "--scene", "--stride"}) {
    EXPECT_NE(help.out.find(flag), std::string::npos) << flag;
  }
}

TEST_F(CaptureCli, ReconstructionBinaryServesAndDrains) {
  Subprocess server({SLAMCAST_RECONSTRUCTION_BINARY, "--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0",
                     "--model-server", "127.0.0.1:" + std::to_string(model_server_->port()), "--device", "cpu",
                     "--voxel-size", "0.01", "--log-level", "warn", "--drain-timeout", "5s"});
  const auto listening = server.wait_for_line("listening on ");
  ASSERT_TRUE(listening);
  const std::string address = listening->substr(listening->find_last_of(' ') + 1);
  EXPECT_NE(server.output().find("metrics on 127.0.0.1:"), std::string::npos) << server.output();
  const CommandResult run = run_command({SLAMCAST_CAPTURE_BINARY, "--synthetic", "--frames", "6", "--target", address,
                                         "--scene", "child", "--rate", "0", "--quiet"});
  EXPECT_EQ(run.exit_code, 0) << run.out;
  server.signal(SIGTERM);
  EXPECT_EQ(server.wait(std::chrono::seconds(20)), 0);
  const auto help = run_command({SLAMCAST_RECONSTRUCTION_BINARY, "--help"});
  ASSERT_EQ(help.exit_code, 0);
  for (const char* text : {"--model-server", "SLAMCAST_MODEL_SERVER", "--device", "SLAMCAST_DEVICE", "--cuda-wait",
                           "SLAMCAST_CUDA_WAIT", "--voxel-size",
                           "--package-blocks", "--package-rate", "--max-sessions", "--frame-queue", "50053", "9103"}) {
    EXPECT_NE(help.out.find(text), std::string::npos) << text;
  }
}

// The TLS uplink flags, given through the environment as a chart or compose file would: the
// binary reaches a model server that requires client certificates (mutual TLS) with its token;
// a bad token file or client certificate stops it at start.
TEST_F(CaptureCli, ReconstructionBinaryUplinkOverMutualTls) {
  TempDir dir;
  const CertificateAuthority ca("internal CA");  // signs both sides' certificates
  const Certificate model_server_certificate = ca.issue("localhost");
  const Certificate client_certificate = ca.issue("reconstruction-0");
  const std::string roots = dir.write("ca.crt", ca.cert_pem());
  const std::string token = dir.write("token", "ingest-token\n");
  const std::string client_cert = dir.write("client.crt", client_certificate.cert_pem);
  const std::string client_key = dir.write("client.key", client_certificate.key_pem);
  model_server::ServerConfig tls = test_config();
  tls.flags.server.tls_cert_file = dir.write("tls.crt", model_server_certificate.cert_pem);
  tls.flags.server.tls_key_file = dir.write("tls.key", model_server_certificate.key_pem);
  tls.flags.server.tls_client_ca_file = roots;
  model_server::ModelServer secure(tls);
  secure.start();

  const std::vector<std::string> argv = {SLAMCAST_RECONSTRUCTION_BINARY, "--listen", "127.0.0.1:0", "--metrics-listen",
                                         "", "--device", "cpu", "--voxel-size", "0.01", "--log-level", "warn"};
  const std::vector<std::string> env = {"SLAMCAST_MODEL_SERVER=127.0.0.1:" + std::to_string(secure.port()),
                                        "SLAMCAST_MODEL_SERVER_TLS_CA=" + roots,
                                        "SLAMCAST_MODEL_SERVER_TLS_SERVER_NAME=localhost",
                                        "SLAMCAST_MODEL_SERVER_TLS_CERT=" + client_cert,
                                        "SLAMCAST_MODEL_SERVER_TLS_KEY=" + client_key,
                                        "SLAMCAST_MODEL_SERVER_TOKEN_FILE=" + token};
  Subprocess server(argv, env);
  const auto listening = server.wait_for_line("listening on ");
  ASSERT_TRUE(listening) << server.output();
  const std::string address = listening->substr(listening->find_last_of(' ') + 1);
  const CommandResult run = run_command({SLAMCAST_CAPTURE_BINARY, "--synthetic", "--frames", "6", "--target", address,
                                         "--scene", "tls-child", "--rate", "0", "--quiet"});
  EXPECT_EQ(run.exit_code, 0) << run.out;
  auto scene = secure.scenes().find("tls-child");
  ASSERT_TRUE(scene);
  scene->drain();
  EXPECT_GT(scene->tsdf_keys().size(), 0u);
  server.signal(SIGTERM);
  EXPECT_EQ(server.wait(std::chrono::seconds(20)), 0);

  std::vector<std::string> missing_token = env;
  missing_token.back() = "SLAMCAST_MODEL_SERVER_TOKEN_FILE=" + dir.path() + "/none";
  const CommandResult refused = run_command(argv, missing_token);
  EXPECT_EQ(refused.exit_code, 1);
  std::vector<std::string> missing_key = env;
  missing_key[4] = "SLAMCAST_MODEL_SERVER_TLS_KEY=" + dir.path() + "/none.key";
  const CommandResult no_key = run_command({"/bin/sh", "-c", shell_command(argv) + " 2>&1"}, missing_key);
  EXPECT_EQ(no_key.exit_code, 1) << no_key.out;
  EXPECT_NE(no_key.out.find("--model-server-tls-key: cannot read"), std::string::npos) << no_key.out;
  const auto help = run_command({SLAMCAST_RECONSTRUCTION_BINARY, "--help"});
  for (const char* text : {"--model-server-tls", "--model-server-tls-ca", "--model-server-tls-server-name",
                           "--model-server-tls-cert", "SLAMCAST_MODEL_SERVER_TLS_CERT", "--model-server-tls-key",
                           "SLAMCAST_MODEL_SERVER_TLS_KEY", "--model-server-token-file",
                           "SLAMCAST_MODEL_SERVER_TOKEN_FILE"}) {
    EXPECT_NE(help.out.find(text), std::string::npos) << text;
  }
}

}  // namespace
}  // namespace slamcast::test
