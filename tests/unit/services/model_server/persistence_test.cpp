// The data directory: acknowledged blocks survive a restart bit for bit (in-process servers
// over the same directory, and the real binary as a child process), snapshots truncate the
// log, and a torn last record is dropped while everything before it is kept.

#include <gtest/gtest.h>

#include <signal.h>

#include <filesystem>
#include <fstream>

#include "support.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

namespace fs = std::filesystem;

std::vector<fs::path> files(const fs::path& dir, const std::string& prefix) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().filename().string().rfind(prefix, 0) == 0) out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

TsdfMap overlay(TsdfMap base, const TsdfMap& top) {
  for (const auto& [k, v] : top) base[k] = v;
  return base;
}

struct Running {
  explicit Running(const std::string& dir, std::chrono::milliseconds snapshots = 0ms) {
    auto config = test_config(dir);
    config.snapshot_interval = snapshots;
    server = std::make_unique<model_server::ModelServer>(config);
    server->start();
    channel = channel_to(server->port());
  }
  std::unique_ptr<model_server::ModelServer> server;
  std::shared_ptr<grpc::Channel> channel;
};

TEST(PersistenceTest, RestartOverTheSameDirectoryRecoversTheModelExactly) {
  TempDir dir;
  const TsdfMap first = make_model(11);
  const TsdfMap second = make_model(12, true);
  const auto batches = record_batches(first, 64);
  const auto refinement = record_batches(second, 64);
  TsdfMap expected;
  McMap expected_mc;
  {
    Running s(dir.path());
    auto source = ingest(s.channel, "kitchen", batches);
    const uint64_t next = batches.size() + 1;
    for (size_t i = 0; i < refinement.size(); ++i) {
      source->send_blocks(next + i, refinement[i], codec::CodecId::kTsdfShuffleZstd);
    }
    // A reset removes a few blocks too.
    std::vector<uint64_t> gone;
    for (const auto& [k, b] : second) {
      if (gone.size() < 20) gone.push_back(k);
    }
    const uint64_t removal = next + refinement.size();
    source->send_removal(removal, 0, gone);
    ASSERT_TRUE(source->wait_ack(removal));
    expected = overlay(first, second);
    for (uint64_t k : gone) expected.erase(k);
    expected_mc = convert_model(expected);
    ASSERT_EQ(difference(expected, export_tsdf(s.channel, "kitchen")), "");
  }
  Running again(dir.path());
  EXPECT_EQ(difference(expected, export_tsdf(again.channel, "kitchen")), "");
  EXPECT_EQ(difference(expected_mc, export_mc(again.channel, "kitchen")), "");
  // The source learns where to resume; a viewer gets the recovered model.
  auto source_ptr = std::make_shared<IngestClient>();
  source_ptr->open(again.channel, "kitchen");
  const auto welcome = source_ptr->welcome();
  ASSERT_TRUE(welcome);
  EXPECT_EQ(welcome->last_durable_sequence(), batches.size() + refinement.size() + 1);
  EXPECT_EQ(welcome->scene_blocks(), expected.size());
  auto viewer = std::make_shared<Viewer>();
  viewer->open(again.channel, "kitchen");
  ASSERT_TRUE(viewer->sync());
  EXPECT_EQ(difference(expected_mc, viewer->model()), "");
}

TEST(PersistenceTest, SnapshotsTruncateTheLogAndRecoverWithTheLogAfterThem) {
  TempDir dir;
  const TsdfMap first = make_model(13);
  const TsdfMap second = make_model(14, true);
  TsdfMap expected;
  const fs::path scene_dir = fs::path(dir.path()) / "scenes" / "shop";
  {
    Running s(dir.path(), 1ms);
    auto source = ingest(s.channel, "shop", record_batches(first, 50));
    // The ticker snapshots within about a second; afterwards only newer segments remain.
    ASSERT_TRUE(eventually([&] { return !files(scene_dir, "snapshot-").empty(); }, 10s));
    ASSERT_TRUE(eventually([&] { return files(scene_dir, "log-").size() == 1; }, 10s));
    const auto refinement = record_batches(second, 50);
    uint64_t sequence = record_batches(first, 50).size() + 1;
    for (const auto& batch : refinement) source->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
    ASSERT_TRUE(source->wait_ack(sequence - 1));
    expected = overlay(first, second);
  }
  ASSERT_FALSE(files(scene_dir, "snapshot-").empty());
  Running again(dir.path());
  EXPECT_EQ(difference(expected, export_tsdf(again.channel, "shop")), "");
  EXPECT_EQ(difference(convert_model(expected), export_mc(again.channel, "shop")), "");
}

TEST(PersistenceTest, ATornLastRecordIsDroppedAndEverythingBeforeItKept) {
  TempDir dir;
  const TsdfMap model = make_model(15);
  const auto batches = record_batches(model, 60);
  ASSERT_GT(batches.size(), 4u);
  const fs::path scene_dir = fs::path(dir.path()) / "scenes" / "torn";
  {
    Running s(dir.path());
    ingest(s.channel, "torn", batches);
  }
  // A crash in the middle of writing the last record: cut it in half.
  const auto segments = files(scene_dir, "log-");
  ASSERT_FALSE(segments.empty());
  const fs::path last = segments.back();
  const auto size = fs::file_size(last);
  const auto last_batch = batches.back().size();
  fs::resize_file(last, size - last_batch / 2);

  TsdfMap expected;
  for (size_t i = 0; i + 1 < batches.size(); ++i) {
    const auto decoded = codec::decode_tsdf_batch(batches[i]);
    for (size_t j = 0; j < decoded.keys.size(); ++j) expected[decoded.keys[j].packed()] = decoded.blocks[j];
  }
  Running again(dir.path());
  EXPECT_EQ(difference(expected, export_tsdf(again.channel, "torn")), "");
  EXPECT_FALSE(files(scene_dir, fs::path(last).filename().string() + ".torn-").empty());
  // The source resends from the last intact record on.
  auto source = std::make_shared<IngestClient>();
  source->open(again.channel, "torn");
  const auto welcome = source->welcome();
  ASSERT_TRUE(welcome);
  EXPECT_EQ(welcome->last_durable_sequence(), batches.size() - 1);
  source->send_blocks(batches.size(), batches.back(), codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(source->wait_ack(batches.size()));
  EXPECT_EQ(difference(model, export_tsdf(again.channel, "torn")), "");

  // Garbage after intact records (a torn header) is dropped the same way.
  source->cancel();
  source->wait();
  again.server.reset();
  const auto now_segments = files(scene_dir, "log-");
  std::ofstream(now_segments.back(), std::ios::binary | std::ios::app) << "SCRC\x10\x00";
  Running third(dir.path());
  EXPECT_EQ(difference(model, export_tsdf(third.channel, "torn")), "");
}

TEST(PersistenceTest, TheBinaryRecoversAfterSigtermAndReportsDurableSequences) {
  TempDir dir;
  const TsdfMap model = make_model(16, true);
  const auto batches = record_batches(model, 80);
  const std::vector<std::string> argv = {SLAMCAST_MODEL_SERVER_BINARY, "--listen", "127.0.0.1:0", "--metrics-listen",
                                         "127.0.0.1:0", "--log-level", "warn"};
  {
    Subprocess server(argv, {"SLAMCAST_MODEL_DATA_DIR=" + dir.path()});
    const auto metrics = server.wait_for_line("metrics on ");
    const auto address = server.wait_for_line("listening on ");
    ASSERT_TRUE(address && metrics);
    const int port = std::stoi(address->substr(address->rfind(':') + 1));
    auto channel = channel_to(port);
    auto source = ingest(channel, "garage", batches);
    source->send_end(batches.size() + 1);
    ASSERT_TRUE(source->wait_ack(batches.size() + 1));
    server.signal(SIGTERM);
    EXPECT_EQ(server.wait(), 0);
  }
  Subprocess server(argv, {"SLAMCAST_MODEL_DATA_DIR=" + dir.path()});
  const auto address = server.wait_for_line("listening on ");
  ASSERT_TRUE(address);
  auto channel = channel_to(std::stoi(address->substr(address->rfind(':') + 1)));
  EXPECT_EQ(difference(model, export_tsdf(channel, "garage")), "");
  EXPECT_EQ(difference(convert_model(model), export_mc(channel, "garage")), "");
  auto source = std::make_shared<IngestClient>();
  source->open(channel, "garage");
  const auto welcome = source->welcome();
  ASSERT_TRUE(welcome);
  EXPECT_EQ(welcome->last_durable_sequence(), batches.size() + 1);
  source->cancel();
  source->wait();
  server.signal(SIGTERM);
  EXPECT_EQ(server.wait(), 0);
}

}  // namespace
}  // namespace slamcast::test
