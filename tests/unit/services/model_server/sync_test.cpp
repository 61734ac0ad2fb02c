// Viewers against a model server on loopback: what they hold at the end must equal the
// server's MC model bit for bit, through resumption, resets, late joins and every codec mode.

#include <gtest/gtest.h>

#include <signal.h>

#include <cstdlib>
#include <filesystem>
#include <random>

#include "slamcast/mc/convert.h"
#include "slamcast/model_server/frustum.h"
#include "support.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

class SyncTest : public ::testing::Test {
 protected:
  void start(model_server::ServerConfig config = test_config()) {
    server_ = std::make_unique<model_server::ModelServer>(std::move(config));
    server_->start();
    channel_ = channel_to(server_->port());
  }
  std::shared_ptr<Viewer> viewer(const std::string& scene, const std::string& session = "",
                                 v1::BlockCodec codec = v1::BLOCK_CODEC_UNSPECIFIED) {
    auto v = std::make_shared<Viewer>();
    v->open(channel_to(server_->port()), scene, session, codec);
    return v;
  }

  std::unique_ptr<model_server::ModelServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
};

TsdfMap overlay(TsdfMap base, const TsdfMap& top) {
  for (const auto& [k, v] : top) base[k] = v;
  return base;
}

uint32_t test_seed() {
  if (const char* s = std::getenv("SLAMCAST_TEST_SEED")) return static_cast<uint32_t>(std::strtoul(s, nullptr, 10));
  return std::random_device{}();
}

TEST_F(SyncTest, TwoViewersOneResumingEndBitExact) {
  start();
  const uint32_t seed = test_seed();
  SCOPED_TRACE("SLAMCAST_TEST_SEED=" + std::to_string(seed));
  std::mt19937 random(seed);

  const TsdfMap first = make_model(1);
  const TsdfMap second = make_model(2, true);  // refinement of every block plus new ones
  auto batches = record_batches(first, 48);
  const auto refinement = record_batches(second, 48);
  batches.insert(batches.end(), refinement.begin(), refinement.end());
  const TsdfMap expected = overlay(first, second);

  auto source = std::make_shared<IngestClient>();
  source->open(channel_, "room");
  ASSERT_TRUE(source->welcome());
  ASSERT_TRUE(source->wait_ack(0));
  auto a = viewer("room");
  auto b = viewer("room");
  ASSERT_TRUE(a->welcome());
  const auto b_welcome = b->welcome();
  ASSERT_TRUE(b_welcome);
  EXPECT_FALSE(b_welcome->resumed());

  // B drops its connection with a request in flight at a random point, and comes back later.
  const size_t drop_at = std::uniform_int_distribution<size_t>(2, batches.size() / 2)(random);
  const size_t back_at = drop_at + std::uniform_int_distribution<size_t>(1, 6)(random);
  std::shared_ptr<Viewer> b2;
  uint64_t sequence = 1;
  for (size_t i = 0; i < batches.size(); ++i) {
    source->send_blocks(sequence++, batches[i], codec::CodecId::kTsdfShuffleZstd);
    ASSERT_TRUE(source->wait_ack(sequence - 1));
    ASSERT_TRUE(a->request(32));
    if (i < drop_at) {
      ASSERT_TRUE(b->request(24));
    } else if (i == drop_at) {
      b->send_request(64);
      b->send_request(64);
      b->cancel();
      b->wait();
    } else if (i == back_at) {
      b2 = std::make_shared<Viewer>(b->model(), b->applied_batch());
      b2->open(channel_to(server_->port()), "room", b_welcome->session_id());
      const auto welcome = b2->welcome();
      ASSERT_TRUE(welcome);
      EXPECT_TRUE(welcome->resumed());
      EXPECT_EQ(welcome->session_id(), b_welcome->session_id());
      EXPECT_GT(welcome->pending_blocks(), 0u);
    } else if (b2) {
      ASSERT_TRUE(b2->request(24));
    }
  }
  if (!b2) {
    b2 = std::make_shared<Viewer>(b->model(), b->applied_batch());
    b2->open(channel_to(server_->port()), "room", b_welcome->session_id());
    ASSERT_TRUE(b2->welcome());
  }
  ASSERT_TRUE(a->sync());
  ASSERT_TRUE(b2->sync());

  const McMap oracle = convert_model(expected);
  ASSERT_GT(oracle.size(), 300u);
  EXPECT_EQ(difference(expected, export_tsdf(channel_, "room")), "");
  const McMap server_model = export_mc(channel_, "room");
  EXPECT_EQ(difference(oracle, server_model), "");
  EXPECT_EQ(difference(server_model, a->model()), "");
  EXPECT_EQ(difference(server_model, b2->model()), "");
}

TEST_F(SyncTest, ViewerJoiningAfterIngestGetsTheWholeModel) {
  start();
  const TsdfMap model = make_model(3, true);
  auto source = ingest(channel_, "lab", record_batches(model, 100));
  const auto batches = record_batches(model, 100).size();
  source->send_end(batches + 1);
  ASSERT_TRUE(source->wait_ack(batches + 1));
  source->writes_done();
  EXPECT_TRUE(source->wait().ok());

  const McMap oracle = convert_model(model);
  auto late = viewer("lab");
  const auto welcome = late->welcome();
  ASSERT_TRUE(welcome);
  EXPECT_FALSE(welcome->resumed());
  EXPECT_EQ(welcome->model_blocks(), oracle.size());
  EXPECT_EQ(welcome->pending_blocks(), oracle.size());
  EXPECT_FALSE(welcome->capture_active());
  EXPECT_EQ(welcome->codec(), v1::BLOCK_CODEC_MC_COMPACT);
  std::optional<v1::ExploreResponse> last;
  do {
    last = late->request(500);
    ASSERT_TRUE(last && last->has_blocks());
  } while (last->blocks().pending_blocks() > 0);
  EXPECT_TRUE(last->blocks().complete());
  EXPECT_EQ(late->blocks_received(), oracle.size());  // each block once: no duplicates
  EXPECT_EQ(late->removals_received(), 0u);           // never told about blocks it never had
  EXPECT_EQ(difference(oracle, late->model()), "");
}

TEST_F(SyncTest, ResetRemovesTheBlocksAtEveryViewer) {
  start();
  const TsdfMap model = make_model(4);
  auto source = ingest(channel_, "hall", record_batches(model, 128));
  uint64_t sequence = record_batches(model, 128).size() + 1;
  auto a = viewer("hall");
  auto b = viewer("hall");
  ASSERT_TRUE(a->sync());
  ASSERT_TRUE(b->sync());
  ASSERT_EQ(difference(convert_model(model), a->model()), "");

  v1::ExploreRequest reset;
  reset.mutable_reset()->set_request_id(77);
  auto* box = reset.mutable_reset()->mutable_region()->mutable_box();
  box->mutable_min()->set_x(0.3f), box->mutable_min()->set_y(0.3f), box->mutable_min()->set_z(0.4f);
  box->mutable_max()->set_x(0.7f), box->mutable_max()->set_y(0.7f), box->mutable_max()->set_z(0.8f);
  a->send(reset);

  // The capture side deletes its blocks inside the region and reports them.
  const auto request = source->next_reset();
  ASSERT_TRUE(request);
  EXPECT_EQ(request->requested_by(), "viewer");
  ASSERT_TRUE(request->region().has_box());
  std::vector<uint64_t> removed;
  TsdfMap rest = model;
  const float block = kVoxel * kBlockSide;
  for (const auto& [key, tsdf] : model) {
    const BlockCoord c = BlockKey(key).coord();
    const float x = (c.x + 0.5f) * block, y = (c.y + 0.5f) * block, z = (c.z + 0.5f) * block;
    if (x >= 0.3f && x <= 0.7f && y >= 0.3f && y <= 0.7f && z >= 0.4f && z <= 0.8f) {
      removed.push_back(key);
      rest.erase(key);
    }
  }
  ASSERT_GT(removed.size(), 10u);
  source->send_removal(sequence, request->reset_id(), removed);
  ASSERT_TRUE(source->wait_ack(sequence));
  const auto done = a->wait_other([](const v1::ExploreResponse& m) { return m.has_reset_done(); });
  ASSERT_TRUE(done);
  EXPECT_EQ(done->reset_done().request_id(), 77u);
  EXPECT_EQ(done->reset_done().removed_blocks(), removed.size());

  ASSERT_TRUE(a->sync());
  ASSERT_TRUE(b->sync());
  EXPECT_GT(a->removals_received(), 0u);
  EXPECT_GT(b->removals_received(), 0u);
  const McMap oracle = convert_model(rest);
  EXPECT_EQ(difference(oracle, export_mc(channel_, "hall")), "");
  EXPECT_EQ(difference(oracle, a->model()), "");
  EXPECT_EQ(difference(oracle, b->model()), "");
  for (uint64_t key : removed) EXPECT_EQ(b->model().count(key), 0u);
}

TEST_F(SyncTest, ExpiredOrUnknownSessionsStartFresh) {
  auto config = test_config();
  config.session_ttl = 200ms;
  start(config);
  const TsdfMap model = make_model(5);
  auto source = ingest(channel_, "ttl", record_batches(model, 200));
  const size_t blocks = convert_model(model).size();

  auto first = viewer("ttl");
  const auto welcome = first->welcome();
  ASSERT_TRUE(welcome);
  ASSERT_TRUE(first->sync());
  first->cancel();
  first->wait();

  auto unknown = viewer("ttl", "no-such-session");
  const auto unknown_welcome = unknown->welcome();
  ASSERT_TRUE(unknown_welcome);
  EXPECT_FALSE(unknown_welcome->resumed());
  EXPECT_NE(unknown_welcome->session_id(), "no-such-session");
  EXPECT_EQ(unknown_welcome->pending_blocks(), blocks);

  std::this_thread::sleep_for(1500ms);  // past the TTL and the server's next housekeeping
  auto again = viewer("ttl", welcome->session_id());
  const auto again_welcome = again->welcome();
  ASSERT_TRUE(again_welcome);
  EXPECT_FALSE(again_welcome->resumed());
  EXPECT_NE(again_welcome->session_id(), welcome->session_id());
  EXPECT_EQ(again_welcome->pending_blocks(), blocks);  // the full model again
}

TEST_F(SyncTest, ResumingWithinTheTtlGetsOnlyWhatChanged) {
  start();
  const TsdfMap model = make_model(6);
  auto source = ingest(channel_, "away", record_batches(model, 200));
  uint64_t sequence = record_batches(model, 200).size() + 1;
  auto v = viewer("away");
  const auto welcome = v->welcome();
  ASSERT_TRUE(welcome);
  ASSERT_TRUE(v->sync());
  v->writes_done();
  EXPECT_TRUE(v->wait().ok());

  // While it is away, a box appears.
  const TsdfMap bigger = make_model(6, true);
  TsdfMap added;
  for (const auto& [k, b] : bigger) {
    if (!model.count(k) || !same_bytes(model.at(k), b)) added[k] = b;
  }
  ASSERT_FALSE(added.empty());
  for (const auto& batch : record_batches(added, 200)) source->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(source->wait_ack(sequence - 1));

  auto back = std::make_shared<Viewer>(v->model(), v->applied_batch());
  back->open(channel_, "away", welcome->session_id());
  const auto back_welcome = back->welcome();
  ASSERT_TRUE(back_welcome);
  EXPECT_TRUE(back_welcome->resumed());
  EXPECT_LT(back_welcome->pending_blocks(), convert_model(bigger).size() / 2);
  EXPECT_GT(back_welcome->pending_blocks(), 0u);
  ASSERT_TRUE(back->sync());
  EXPECT_EQ(difference(convert_model(bigger), back->model()), "");
}

TEST_F(SyncTest, StrategiesPickTheirBlocks) {
  start();
  const TsdfMap model = make_model(7, true);
  // Two ingest steps with disjoint keys: generation order must serve the first one first.
  TsdfMap early, late;
  for (const auto& [k, b] : model) (BlockKey(k).coord().x < 6 ? early : late)[k] = b;
  auto source = std::make_shared<IngestClient>();
  source->open(channel_, "order");
  ASSERT_TRUE(source->welcome());
  auto ordered = viewer("order");
  auto visible = viewer("order");
  auto random = viewer("order");
  ASSERT_TRUE(ordered->welcome() && visible->welcome() && random->welcome());
  uint64_t sequence = 1;
  for (const auto& batch : record_batches(early, 1000)) source->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(source->wait_ack(sequence - 1));
  for (const auto& batch : record_batches(late, 1000)) source->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(source->wait_ack(sequence - 1));

  std::vector<BlockKey> early_keys;
  for (const auto& [k, b] : early) early_keys.emplace_back(k);
  const auto affected_early = mc::affected_mc_blocks(early_keys);
  const McMap early_mc = [&] {
    McMap m;
    const McMap all = convert_model(early);
    return all;
  }();
  const auto first = ordered->request(static_cast<uint32_t>(early_mc.size() / 2));
  ASSERT_TRUE(first && first->has_blocks());
  const auto got = codec::decode_mc_batch(std::span<const uint8_t>(
      reinterpret_cast<const uint8_t*>(first->blocks().blocks().payload().data()), first->blocks().blocks().payload().size()));
  ASSERT_EQ(got.keys.size(), early_mc.size() / 2);
  for (BlockKey k : got.keys) EXPECT_TRUE(std::binary_search(affected_early.begin(), affected_early.end(), k));

  // A camera at the room's corner looking along +x at the sphere, seeing part of the model.
  v1::ViewFrustum view;
  auto* in = view.mutable_intrinsics();
  in->set_width(64), in->set_height(48), in->set_fx(60), in->set_fy(60), in->set_cx(31.5f), in->set_cy(23.5f);
  auto* pose = view.mutable_pose();
  // Camera z along world +x, camera x along world +y, camera y along world +z... a rotation
  // whose columns are the camera axes in world coordinates.
  const float r[9] = {0, 0, 1, 1, 0, 0, 0, 1, 0};
  for (float v : r) pose->add_rotation(v);
  pose->mutable_translation()->set_x(-0.2f), pose->mutable_translation()->set_y(0.5f), pose->mutable_translation()->set_z(0.45f);
  view.set_near(0.1f);
  view.set_far(0.65f);
  Pose camera;
  for (int i = 0; i < 9; ++i) camera.rotation.m[i] = r[i];
  camera.translation = {-0.2f, 0.5f, 0.45f};
  const model_server::BlockFrustum frustum(camera, Intrinsics{64, 48, 60, 60, 31.5f, 23.5f}, 0.1f, 0.65f, kVoxel);
  size_t visible_total = 0;
  for (const auto& [k, b] : convert_model(model)) visible_total += frustum.visible(BlockKey(k)) ? 1 : 0;
  ASSERT_GT(visible_total, 20u);
  ASSERT_LT(visible_total, convert_model(model).size() / 2);
  const auto seen = visible->request(static_cast<uint32_t>(visible_total), v1::REQUEST_STRATEGY_VISIBLE_FIRST, &view);
  ASSERT_TRUE(seen && seen->has_blocks());
  const auto seen_blocks = codec::decode_mc_batch(std::span<const uint8_t>(
      reinterpret_cast<const uint8_t*>(seen->blocks().blocks().payload().data()), seen->blocks().blocks().payload().size()));
  EXPECT_EQ(seen_blocks.keys.size(), visible_total);
  for (BlockKey k : seen_blocks.keys) EXPECT_TRUE(frustum.visible(k));

  const auto sample = random->request(50, v1::REQUEST_STRATEGY_RANDOM);
  ASSERT_TRUE(sample && sample->has_blocks());
  EXPECT_EQ(sample->blocks().blocks().block_count(), 50u);
  // Whatever the strategy, every viewer ends with the whole model.
  for (auto* v : {ordered.get(), visible.get(), random.get()}) {
    ASSERT_TRUE(v->sync(300));
    EXPECT_EQ(difference(convert_model(model), v->model()), "");
  }
}

TEST_F(SyncTest, McZstdSessionsAndThePapersPerRequestCompressionAreExactToo) {
  auto config = test_config();
  config.compress_once = false;
  for (const bool compress_once : {true, false}) {
    SCOPED_TRACE(compress_once ? "compress once" : "per request");
    config.compress_once = compress_once;
    start(config);
    const TsdfMap model = make_model(8);
    auto source = ingest(channel_, "codecs", record_batches(model, 150));
    auto v = viewer("codecs", "", v1::BLOCK_CODEC_MC_ZSTD);
    const auto welcome = v->welcome();
    ASSERT_TRUE(welcome);
    EXPECT_EQ(welcome->codec(), v1::BLOCK_CODEC_MC_ZSTD);
    const auto batch = v->request(100);
    ASSERT_TRUE(batch && batch->has_blocks());
    EXPECT_EQ(batch->blocks().blocks().codec(), v1::BLOCK_CODEC_MC_ZSTD);
    const auto& payload = batch->blocks().blocks().payload();
    const auto header = codec::read_batch_header(
        std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(payload.data()), payload.size()));
    EXPECT_EQ(header.layout, compress_once ? codec::BatchLayout::kPerBlock : codec::BatchLayout::kWholeBatch);
    ASSERT_TRUE(v->sync());
    EXPECT_EQ(difference(convert_model(model), v->model()), "");
    source->cancel();
    source->wait();
    v->cancel();
    v->wait();
    server_.reset();
  }
}

TEST_F(SyncTest, AStalledViewerHoldsUpNobody) {
  auto config = test_config();
  config.stream_queue_messages = 4;
  start(config);
  const TsdfMap model = make_model(9, true);
  const auto batches = record_batches(model, 40);
  auto source = std::make_shared<IngestClient>();
  source->open(channel_, "busy");
  ASSERT_TRUE(source->welcome());

  auto stalled = viewer("busy");
  ASSERT_TRUE(stalled->welcome());
  stalled->pause_reads();  // reads nothing from here on, but keeps asking
  for (int i = 0; i < 200; ++i) stalled->send_request(512);
  auto healthy = viewer("busy");
  ASSERT_TRUE(healthy->welcome());

  uint64_t sequence = 1;
  for (const auto& batch : batches) {
    source->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
    ASSERT_TRUE(source->wait_ack(sequence - 1, 5s)) << "ingest held up at " << sequence - 1;
    ASSERT_TRUE(healthy->request(64));
  }
  ASSERT_TRUE(healthy->sync());
  EXPECT_EQ(difference(convert_model(model), healthy->model()), "");

  // The stalled viewer catches up once it reads again: answers in order, nothing lost.
  stalled->resume_reads();
  for (uint64_t id = 1; id <= 200; ++id) ASSERT_TRUE(stalled->answer(id)) << id;
  ASSERT_TRUE(stalled->sync());
  EXPECT_EQ(difference(convert_model(model), stalled->model()), "");
}

TEST_F(SyncTest, PosesTexturesAndPeersAreRelayed) {
  start();
  auto source = ingest(channel_, "meet", record_batches(make_model(10), 400));
  auto a = viewer("meet");
  auto b = viewer("meet");
  const auto wa = a->welcome();
  const auto wb = b->welcome();
  ASSERT_TRUE(wa && wb);
  EXPECT_TRUE(wa->capture_active());

  v1::IngestRequest camera;
  auto* update = camera.mutable_camera();
  for (float v : {1.f, 0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f}) update->mutable_pose()->add_rotation(v);
  update->mutable_pose()->mutable_translation()->set_z(1.5f);
  update->mutable_intrinsics()->set_width(640), update->mutable_intrinsics()->set_height(480);
  update->mutable_intrinsics()->set_fx(525), update->mutable_intrinsics()->set_fy(525);
  update->set_tracking(v1::TRACKING_STATE_TRACKING);
  source->send(camera);

  v1::ExploreRequest pose;
  for (float v : {1.f, 0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f}) pose.mutable_pose()->mutable_pose()->add_rotation(v);
  pose.mutable_pose()->mutable_pose()->mutable_translation()->set_x(2.0f);
  a->send(pose);

  auto has_peers = [&](uint64_t viewer_id) {
    return [viewer_id](const v1::ExploreResponse& m) {
      if (!m.has_peers()) return false;
      bool camera = false, other = false;
      for (const auto& p : m.peers().peers()) {
        camera |= p.kind() == v1::PEER_KIND_CAPTURE_CAMERA && p.intrinsics().width() == 640 &&
                  p.tracking() == v1::TRACKING_STATE_TRACKING;
        other |= p.kind() == v1::PEER_KIND_VIEWER && p.peer_id() == viewer_id && p.pose().translation().x() == 2.0f;
      }
      return camera && other;
    };
  };
  EXPECT_TRUE(b->wait_other(has_peers(wa->peer_id())));
  // A is never told about itself.
  const auto a_peers = a->wait_other([](const v1::ExploreResponse& m) { return m.has_peers(); });
  ASSERT_TRUE(a_peers);
  for (const auto& p : a_peers->peers().peers()) EXPECT_NE(p.peer_id(), wa->peer_id());

  // Texture: B asks, the capture side answers, only B gets it, with its own request id.
  v1::ExploreRequest ask;
  ask.mutable_texture_request()->set_request_id(5);
  b->send(ask);
  const auto forwarded = source->next_texture_request();
  ASSERT_TRUE(forwarded);
  EXPECT_EQ(forwarded->requester_name(), "viewer");
  v1::IngestRequest image;
  image.mutable_texture()->set_request_id(forwarded->request_id());
  image.mutable_texture()->mutable_image()->set_codec(v1::COLOR_CODEC_RAW_RGB8);
  image.mutable_texture()->mutable_image()->set_width(2);
  image.mutable_texture()->mutable_image()->set_height(1);
  image.mutable_texture()->mutable_image()->set_data(std::string(6, '\x7f'));
  source->send(image);
  const auto texture = b->wait_other([](const v1::ExploreResponse& m) { return m.has_texture(); });
  ASSERT_TRUE(texture);
  EXPECT_EQ(texture->texture().request_id(), 5u);
  EXPECT_EQ(texture->texture().image().data(), std::string(6, '\x7f'));
  // An image for nobody is an error on the ingest side; request id 0 goes to everyone.
  image.mutable_texture()->set_request_id(987654);
  source->send(image);
  EXPECT_TRUE(eventually([&] { return !source->errors().empty(); }));
  EXPECT_EQ(source->errors().at(0).code(), static_cast<int>(grpc::StatusCode::NOT_FOUND));
  image.mutable_texture()->set_request_id(0);
  source->send(image);
  EXPECT_TRUE(a->wait_other([](const v1::ExploreResponse& m) { return m.has_texture() && m.texture().request_id() == 0; }));

  // Without a capture, texture and reset requests fail at once.
  source->writes_done();
  EXPECT_TRUE(source->wait().ok());
  EXPECT_TRUE(eventually([&] {
    const auto r = a->request(1);
    return r && r->has_blocks() && !r->blocks().capture_active();
  }));
  v1::ExploreRequest again;
  again.mutable_texture_request()->set_request_id(6);
  a->send(again);
  const auto refused = a->wait_other([](const v1::ExploreResponse& m) { return m.has_error() && m.error().request_id() == 6; });
  ASSERT_TRUE(refused);
  EXPECT_EQ(refused->error().code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));
}

// A live capture re-ingests blocks a synced viewer holds: with the paper's per-request
// compression too, the viewer gets every changed block. The binary runs twice in a row (as
// server_bench starts it once per mode) where SLAMCAST_DATA_DIR names the test data, as in CI;
// that is not the server's data directory, so the second run does not recover the first run's
// scene and take the re-ingest for resends of batches it holds.
TEST(SyncBinaryTest, ReingestedBlocksReachAPerRequestViewerRunAfterRun) {
  TempDir test_data;
  for (const bool compress_once : {true, false}) {
    SCOPED_TRACE(compress_once ? "compress once" : "per request");
    Subprocess server({SLAMCAST_MODEL_SERVER_BINARY, "--listen", "127.0.0.1:0", "--metrics-listen", "", "--log-level",
                       "warn", "--compress-once", compress_once ? "true" : "false"},
                      {"SLAMCAST_DATA_DIR=" + test_data.path()});
    const auto address = server.wait_for_line("listening on ");
    ASSERT_TRUE(address);
    auto channel = channel_to(std::stoi(address->substr(address->rfind(':') + 1)));

    // Each run its own model, and a new colour for every other block of it.
    const TsdfMap model = make_model(compress_once ? 61 : 62);
    TsdfMap changed;
    bool pick = true;
    for (const auto& [key, block] : model) {
      if ((pick = !pick)) continue;
      TsdfBlock recoloured = block;
      for (auto& voxel : recoloured.voxels) voxel.r ^= 1;
      changed.emplace(key, recoloured);
    }
    const McMap first = convert_model(model);
    const McMap expected = convert_model(overlay(model, changed));
    size_t changed_mc = 0;
    for (const auto& [key, block] : expected) changed_mc += !first.contains(key) || !same_bytes(first.at(key), block);
    ASSERT_GT(changed_mc, 50u);

    auto source = std::make_shared<IngestClient>();
    source->open(channel, "live");
    const auto welcome = source->welcome();
    ASSERT_TRUE(welcome);
    EXPECT_EQ(welcome->scene_blocks(), 0u);
    EXPECT_EQ(welcome->last_durable_sequence(), 0u);
    uint64_t sequence = 1;
    for (const auto& batch : record_batches(model, 64)) {
      source->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
    }
    ASSERT_TRUE(source->wait_ack(sequence - 1));
    auto viewer = std::make_shared<Viewer>();
    viewer->open(channel, "live");
    ASSERT_TRUE(viewer->welcome());
    ASSERT_TRUE(viewer->sync(512));
    ASSERT_EQ(difference(first, viewer->model()), "");

    for (const auto& batch : record_batches(changed, 64)) {
      source->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
    }
    ASSERT_TRUE(source->wait_ack(sequence - 1));
    const size_t received = viewer->blocks_received();
    ASSERT_TRUE(viewer->sync(512));
    EXPECT_EQ(viewer->blocks_received() - received, changed_mc);
    EXPECT_EQ(difference(expected, viewer->model()), "");
    EXPECT_EQ(difference(export_mc(channel, "live"), viewer->model()), "");

    source->cancel();
    source->wait();
    viewer->cancel();
    viewer->wait();
    server.signal(SIGTERM);
    EXPECT_EQ(server.wait(), 0);
  }
  EXPECT_FALSE(std::filesystem::exists(std::filesystem::path(test_data.path()) / "scenes"));
}

}  // namespace
}  // namespace slamcast::test
