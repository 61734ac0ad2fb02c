// slamcast-explore as a child process, through a gateway in front of a model server: exports,
// the rendered picture (not blank, where the model projects), the benchmark CSV and clear
// errors for bad tokens, unknown scenes and sessions.

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "fixture.h"
#include "slamcast/client/render.h"
#include "slamcast/dataset/image_io.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

class ExploreCliTest : public GatewayClientTest {
 protected:
  void SetUp() override {
    GatewayClientTest::SetUp();
    model_ = make_model(9, true);
    const auto batches = record_batches(model_, 200);
    auto source = ingest(channel_, "lab", batches);
    end_capture(*source, batches.size() + 1);
  }
  // Runs the CLI with stderr folded into the output.
  CommandResult explore(const std::vector<std::string>& args) {
    std::string command = std::string("exec '") + SLAMCAST_EXPLORE_BIN + "' --target " + runner_->address();
    for (const auto& a : args) command += " '" + a + "'";
    return run_command({"/bin/sh", "-c", command + " 2>&1"});
  }

  TsdfMap model_;
  TempDir dir_;
};

TEST_F(ExploreCliTest, ExportsAndRendersThePictureWhereTheModelProjects) {
  const std::string png = dir_.path() + "/view.png", glb = dir_.path() + "/lab.glb", ply = dir_.path() + "/lab.ply",
                    json = dir_.path() + "/summary.json", csv = dir_.path() + "/progress.csv";
  // Looking along +z from 1.5 m in front of the scene, 320x240 with a 60 degree field of view
  // (from the floor's solid side: --two-sided, so that every vertex counts).
  const auto result = explore({"--scene", "lab", "--token", token("lab", rpc::Role::kExplore), "--png", png, "--view",
                               "0.5,0.5,-1.5,0,0,0,1", "--size", "320x240", "--fov", "60", "--two-sided", "--glb", glb, "--ply", ply,
                               "--summary-json", json, "--progress-csv", csv, "--timeout", "30s"});
  ASSERT_EQ(result.exit_code, 0) << result.out;
  EXPECT_NE(result.out.find("complete"), std::string::npos) << result.out;
  EXPECT_GT(std::filesystem::file_size(glb), 10000u);
  EXPECT_GT(std::filesystem::file_size(ply), 10000u);
  std::ifstream summary(json);
  std::stringstream s;
  s << summary.rdbuf();
  EXPECT_NE(s.str().find("\"complete\": true"), std::string::npos) << s.str();
  std::ifstream progress(csv);
  std::string header;
  std::getline(progress, header);
  EXPECT_EQ(header.rfind("time_s,connected,blocks_received,bytes_received", 0), 0u);

  // The expected picture extent: the server's model meshed, every vertex projected.
  client::ModelStore reference(kVoxel);
  std::vector<BlockKey> keys;
  std::vector<McBlock> blocks;
  for (const auto& [k, b] : export_mc(channel_, "lab")) {
    keys.emplace_back(k);
    blocks.push_back(b);
  }
  reference.apply(keys, blocks, {});
  const mc::Mesh mesh = reference.mesh();
  ASSERT_GT(mesh.triangle_count(), 1000u);
  Pose pose;
  pose.translation = {0.5f, 0.5f, -1.5f};
  const Intrinsics k = client::intrinsics_for(320, 240, 60);
  float u0 = 1e9f, v0 = 1e9f, u1 = -1e9f, v1 = -1e9f;
  for (const Vec3f& p : mesh.positions) {
    const Vec2f uv = k.project(pose.inverse() * p);
    u0 = std::min(u0, uv.x);
    v0 = std::min(v0, uv.y);
    u1 = std::max(u1, uv.x);
    v1 = std::max(v1, uv.y);
  }
  ASSERT_GT(u0, 0);
  ASSERT_LT(u1, 319);

  const dataset::ColorImage image = dataset::read_color_image(png);
  ASSERT_EQ(image.width(), 320);
  ASSERT_EQ(image.height(), 240);
  const Rgb8 background = client::RenderOptions{}.background;
  int x0 = 1 << 20, y0 = 1 << 20, x1 = -1, y1 = -1;
  size_t drawn = 0;
  for (int y = 0; y < image.height(); ++y) {
    for (int x = 0; x < image.width(); ++x) {
      if (image(x, y) == background) continue;
      ++drawn;
      x0 = std::min(x0, x);
      y0 = std::min(y0, y);
      x1 = std::max(x1, x);
      y1 = std::max(y1, y);
    }
  }
  EXPECT_GT(drawn, 320u * 240u / 10) << "the picture is (nearly) blank";
  EXPECT_NEAR(x0, u0, 2);
  EXPECT_NEAR(x1, u1, 2);
  EXPECT_NEAR(y0, v0, 2);
  EXPECT_NEAR(y1, v1, 2);
}

TEST_F(ExploreCliTest, OverviewPictureAndUnknownSession) {
  const std::string png = dir_.path() + "/overview.png";
  const auto result = explore({"--scene", "lab", "--token", token("lab", rpc::Role::kExplore), "--session",
                               "forgotten-session", "--png", png, "--size", "160x120", "--two-sided", "--timeout", "30s"});
  ASSERT_EQ(result.exit_code, 0) << result.out;
  EXPECT_NE(result.out.find("session forgotten-session is unknown or expired"), std::string::npos) << result.out;
  const dataset::ColorImage image = dataset::read_color_image(png);
  size_t drawn = 0;
  for (const Rgb8& p : image.pixels()) drawn += p == client::RenderOptions{}.background ? 0 : 1;
  EXPECT_GT(drawn, 160u * 120u / 10);
}

TEST_F(ExploreCliTest, MeasuresBetweenTwoPickedPixels) {
  // From 1.5 m in front, the floor (z = 0.2, MC vertices half a voxel off) fills the middle of a
  // 320x240, 60 degree picture: 100 pixels apart at depth d are 100 d / f metres apart.
  const auto result = explore({"--scene", "lab", "--token", token("lab", rpc::Role::kExplore), "--view",
                               "0.5,0.5,-1.5,0,0,0,1", "--size", "320x240", "--fov", "60", "--measure",
                               "109.5,119.5,209.5,119.5", "--log-level", "error"});
  ASSERT_EQ(result.exit_code, 0) << result.out;
  const auto at = result.out.find("distance ");
  ASSERT_NE(at, std::string::npos) << result.out;
  const double distance = std::stod(result.out.substr(at + 9));
  const double f = client::intrinsics_for(320, 240, 60).fx;
  EXPECT_NEAR(distance, 100 * (0.2 - 0.005 + 1.5) / f, 0.01) << result.out;
}

TEST_F(ExploreCliTest, StateFileResumesTheSessionInTheNextRun) {
  const std::string state = dir_.path() + "/viewer.state", json = dir_.path() + "/again.json";
  auto result = explore({"--scene", "lab", "--token", token("lab", rpc::Role::kExplore), "--state", state});
  ASSERT_EQ(result.exit_code, 0) << result.out;
  ASSERT_TRUE(std::filesystem::exists(state));
  result = explore({"--scene", "lab", "--token", token("lab", rpc::Role::kExplore), "--state", state, "--summary-json",
                    json});
  ASSERT_EQ(result.exit_code, 0) << result.out;
  EXPECT_NE(result.out.find("(resumed)"), std::string::npos) << result.out;
  std::ifstream in(json);
  std::stringstream s;
  s << in.rdbuf();
  EXPECT_NE(s.str().find("\"blocks_received\": 0,"), std::string::npos) << s.str();  // nothing new to send
  EXPECT_EQ(s.str().find("\"local_blocks\": 0,"), std::string::npos) << s.str();     // the model came from the file
}

TEST_F(ExploreCliTest, BadInputGivesClearErrors) {
  auto result = explore({"--scene", "lab", "--token", "sc1.garbage"});
  EXPECT_EQ(result.exit_code, 1) << result.out;
  EXPECT_NE(result.out.find("not authenticated"), std::string::npos) << result.out;

  result = explore({"--scene", "lab", "--token", token("elsewhere", rpc::Role::kExplore)});
  EXPECT_EQ(result.exit_code, 1) << result.out;
  EXPECT_NE(result.out.find("no permission for scene 'lab'"), std::string::npos) << result.out;

  // The gateway lets the token through; the model server does not hold the scene.
  result = explore({"--scene", "nowhere", "--token", token("nowhere", rpc::Role::kExplore)});
  EXPECT_EQ(result.exit_code, 1) << result.out;
  EXPECT_NE(result.out.find("scene 'nowhere' not found"), std::string::npos) << result.out;

  result = explore({"--scene", "lab", "--token", token("lab", rpc::Role::kExplore), "--view", "1,2,3", "--png", "x.png"});
  EXPECT_EQ(result.exit_code, 1) << result.out;
  EXPECT_NE(result.out.find("tx,ty,tz,qx,qy,qz,qw"), std::string::npos) << result.out;

  result = explore({"--scene", "lab", "--bench", "fast"});
  EXPECT_EQ(result.exit_code, 1) << result.out;
  EXPECT_NE(result.out.find("--bench"), std::string::npos) << result.out;

  result = explore({"--no-such-flag"});
  EXPECT_NE(result.exit_code, 0);
}

TEST_F(ExploreCliTest, BenchPrintsBandwidthOverTimeAsCsv) {
  const auto result = explore({"--scene", "lab", "--token", token("lab", rpc::Role::kExplore), "--bench", "50,64",
                               "--bench-duration", "2s", "--bench-interval", "500ms", "--log-level", "error"});
  ASSERT_EQ(result.exit_code, 0) << result.out;
  std::stringstream lines(result.out);
  std::string line;
  std::getline(lines, line);
  EXPECT_EQ(line.rfind("time_s,viewers,requests,answered,blocks,bytes,bytes_per_s", 0), 0u) << line;
  int rows = 0;
  uint64_t blocks = 0;
  while (std::getline(lines, line)) {
    std::vector<std::string> cells;
    std::stringstream row(line);
    std::string cell;
    while (std::getline(row, cell, ',')) cells.push_back(cell);
    ASSERT_EQ(cells.size(), 12u) << line;
    blocks += std::stoull(cells[4]);
    ++rows;
  }
  EXPECT_GE(rows, 3);
  EXPECT_GT(blocks, 0u);
}

}  // namespace
}  // namespace slamcast::test
