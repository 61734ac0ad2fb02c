// Handoffs between model servers (ingest.proto, step 7): a server that holds a stored copy of a
// scene another server of the ring owns moves it there over real gRPC and deletes its own; the
// owner keeps the newest copy. In-process servers on loopback with data directories, the ring in
// a file that is replaced (as a mounted ConfigMap is).

#include "ring_fixture.h"

namespace slamcast::test {
namespace {

namespace fs = std::filesystem;
using model_server::ModelServer;
using model_server::ServerConfig;

constexpr const char* kArriving = "scene is arriving";

class HandoffTest : public RingTest {
 protected:
  // An ingest hello of `hello` on `replica`: the call's end when it is not welcomed.
  static std::pair<std::optional<v1::IngestWelcome>, std::shared_ptr<IngestClient>> ingest_hello(
      Replica& replica, const v1::IngestHello& hello) {
    auto client = std::make_shared<IngestClient>();
    client->open(replica.channel(), hello);
    return {client->welcome(), client};
  }

  static v1::IngestHello handoff_hello(const std::string& scene, uint64_t revision) {
    v1::IngestHello hello;
    hello.set_scene_id(scene);
    hello.set_source_id("handoff-test");
    hello.set_voxel_size(kVoxel);
    hello.set_truncation_distance(kTruncation);
    hello.set_clears_scene(true);
    hello.mutable_handoff()->set_revision(revision);
    hello.mutable_handoff()->set_sender("127.0.0.1:1");
    return hello;
  }

  // Slow handoffs (a bandwidth limit of the sender), so that tests can act while one runs.
  static void slow(ServerConfig& config) {
    config.handoff_max_bytes_per_second = 600 << 10;  // about 2 s for make_model()
    config.handoff_batch_blocks = 40;
  }

  // Waits until `replica` is taking a handoff of the scene (blocks arrived, not all).
  static bool arriving_with_blocks(Replica& replica, const std::string& scene) {
    return eventually(
        [&] {
          const auto s = replica.scene(scene);
          return s && s->arriving() && s->tsdf_block_count() > 0;
        },
        20s);
  }
};

// Two servers hold copies of a scene that neither owns (the ring is only B): the newer copy (C,
// captured later) ends up on B, whichever handoff comes first; A's and C's copies are deleted
// (memory and disk); B keeps the copy and its revision across a restart.
TEST_F(HandoffTest, TheNewestOfTwoOldHoldersWins) {
  Replica a(ring_), b(ring_), c(ring_);
  a.start();
  b.start();
  c.start();
  const std::string scene = scene_of({b.address()}, b.address());
  const TsdfMap older = make_model(1, true);
  const TsdfMap newer = make_model(2);
  seed(a, scene, older, "capture-a");
  seed(c, scene, newer, "capture-c");
  const uint64_t revision_a = a.scene(scene)->revision();
  const uint64_t revision_c = c.scene(scene)->revision();
  ASSERT_LT(revision_a, revision_c);

  set_ring({b.address()});
  ASSERT_TRUE(eventually([&] { return gone(a, scene) && gone(c, scene); }, 30s));
  ASSERT_TRUE(b.scene(scene));
  EXPECT_EQ(difference(newer, stored_blocks(b.server(), scene)), "");
  EXPECT_EQ(b.scene(scene)->revision(), revision_c);
  EXPECT_FALSE(b.scene(scene)->arriving());
  EXPECT_EQ(a.metric("slamcast_model_server_copies_dropped_total"), 1.0);
  EXPECT_EQ(c.metric("slamcast_model_server_copies_dropped_total"), 1.0);
  EXPECT_EQ(c.metric("slamcast_model_server_handoffs_completed_total"), 1.0);
  // A came first (and C's newer copy replaced it) or second (and B refused it).
  EXPECT_EQ(a.metric("slamcast_model_server_handoffs_completed_total") +
                a.metric("slamcast_model_server_handoffs_refused_total"),
            1.0);
  EXPECT_GT(c.metric("slamcast_model_server_handoff_sent_bytes_total"), 0.0);
  // A's viewers are sent to the owner.
  const grpc::Status at_a = viewer_status(a, scene);
  EXPECT_EQ(at_a.error_code(), grpc::StatusCode::UNAVAILABLE) << at_a.error_message();
  EXPECT_NE(at_a.error_message().find("scene moved"), std::string::npos) << at_a.error_message();

  b.stop();
  b.start();
  EXPECT_EQ(difference(newer, stored_blocks(b.server(), scene)), "");
  EXPECT_EQ(b.scene(scene)->revision(), revision_c);
  auto viewer = std::make_shared<Viewer>();
  viewer->open(b.channel(), scene);
  ASSERT_TRUE(viewer->welcome());
  ASSERT_TRUE(viewer->sync());
  EXPECT_EQ(difference(convert_model(newer), viewer->model()), "");
  viewer->cancel();
}

// While a handoff streams into B, B's viewers are told the scene is arriving and a capture's
// hello is turned away (retry); after it, the capture goes on from the whole handed-off model.
TEST_F(HandoffTest, ACaptureWaitsForTheArrival) {
  Replica a(ring_, slow), b(ring_);
  a.start();
  b.start();
  const std::string scene = scene_of({b.address()}, b.address());
  const TsdfMap handed = make_model(3);
  seed(a, scene, handed, "capture-a");

  set_ring({b.address()});
  ASSERT_TRUE(arriving_with_blocks(b, scene));
  const grpc::Status viewer = viewer_status(b, scene);
  EXPECT_EQ(viewer.error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_NE(viewer.error_message().find(kArriving), std::string::npos) << viewer.error_message();
  auto early = std::make_shared<IngestClient>();
  early->open(b.channel(), scene, "capture-b");
  EXPECT_FALSE(early->welcome());
  const grpc::Status refused = early->wait();
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::UNAVAILABLE) << refused.error_message();
  EXPECT_FALSE(gone(a, scene)) << "the copy went before the owner had all of it";

  ASSERT_TRUE(eventually([&] { return gone(a, scene); }, 30s));
  EXPECT_EQ(difference(handed, stored_blocks(b.server(), scene)), "");
  const uint64_t handed_revision = b.scene(scene)->revision();
  // The capture, retried: its blocks go onto the handed-off model.
  auto capture = std::make_shared<IngestClient>();
  capture->open(b.channel(), scene, "capture-b");
  const auto welcome = capture->welcome();
  ASSERT_TRUE(welcome);
  EXPECT_EQ(welcome->scene_blocks(), handed.size());
  EXPECT_EQ(welcome->scene_revision(), handed_revision);
  const TsdfMap refined = make_model(4, true);
  uint64_t sequence = 0;
  for (const auto& batch : record_batches(refined, 100)) capture->send_blocks(++sequence, batch, codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(capture->wait_ack(sequence));
  TsdfMap expected = handed;
  for (const auto& [key, block] : refined) expected[key] = block;
  EXPECT_EQ(difference(expected, stored_blocks(b.server(), scene)), "");
  EXPECT_GT(b.scene(scene)->revision(), handed_revision);
  capture->cancel();
}

// The ring changes and changes back while a handoff runs (A -> B -> A): A breaks the handoff off
// and keeps its copy whole, B drops what had arrived; when the ring gives the scene to B again,
// the next handoff completes.
TEST_F(HandoffTest, TheRingFlappingBackBreaksTheHandoffOff) {
  Replica a(ring_, slow), b(ring_);
  a.start();
  b.start();
  set_ring({a.address()});
  const std::string scene = scene_of({a.address(), b.address()}, b.address());
  const TsdfMap model = make_model(5, true);
  seed(a, scene, model, "capture-a");

  set_ring({a.address(), b.address()});
  ASSERT_TRUE(arriving_with_blocks(b, scene));
  set_ring({a.address()});
  ASSERT_TRUE(eventually([&] { return !b.scene(scene); }, 20s)) << "B kept the unfinished arrival";
  EXPECT_EQ(difference(model, stored_blocks(a.server(), scene)), "");
  EXPECT_GE(a.metric("slamcast_model_server_handoffs_failed_total"), 1.0);
  EXPECT_EQ(viewer_status(a, scene).error_code(), grpc::StatusCode::OK) << "A's viewers must stay";

  set_ring({a.address(), b.address()});
  ASSERT_TRUE(eventually([&] { return gone(a, scene); }, 30s));
  EXPECT_EQ(difference(model, stored_blocks(b.server(), scene)), "");
  EXPECT_EQ(a.metric("slamcast_model_server_handoffs_completed_total"), 1.0);
}

// A capture claims the scene on A (a reconstruction that still routes there) while A hands it
// to B: the handoff breaks off, the copy stays whole with the capture's blocks, and the next
// handoff, of the newer copy, gives B all of it.
TEST_F(HandoffTest, ACaptureOnTheSenderBreaksTheHandoffOff) {
  Replica a(ring_, slow), b(ring_);
  a.start();
  b.start();
  const std::string scene = scene_of({b.address()}, b.address());
  const TsdfMap model = make_model(12);
  seed(a, scene, model, "capture-a");
  const uint64_t revision = a.scene(scene)->revision();

  set_ring({b.address()});
  ASSERT_TRUE(arriving_with_blocks(b, scene));
  auto late = std::make_shared<IngestClient>();
  late->open(a.channel(), scene, "late-capture");
  ASSERT_TRUE(late->welcome());
  const TsdfMap extra = make_model(13, true);
  uint64_t sequence = 0;
  for (const auto& batch : record_batches(extra, 100)) late->send_blocks(++sequence, batch, codec::CodecId::kTsdfShuffleZstd);
  late->send_end(++sequence);
  ASSERT_TRUE(late->wait_ack(sequence));
  EXPECT_GT(a.scene(scene)->revision(), revision);
  EXPECT_TRUE(eventually([&] { return a.metric("slamcast_model_server_handoffs_failed_total") >= 1.0; }))
      << "the handoff went on while a capture changed the copy";
  late->writes_done();
  ASSERT_TRUE(late->wait().ok());

  TsdfMap expected = model;
  for (const auto& [key, block] : extra) expected[key] = block;
  ASSERT_TRUE(eventually([&] { return gone(a, scene); }, 30s));
  EXPECT_EQ(difference(expected, stored_blocks(b.server(), scene)), "");
  EXPECT_FALSE(b.scene(scene)->arriving());
}

// A is killed in the middle of a handoff to B, which held an older copy at another voxel size:
// B stays arriving (across its own restart too), A's copy is whole on disk, and after A's
// restart the next attempt completes with A's model and voxel size.
TEST_F(HandoffTest, AnInterruptedHandoffCompletesNextTime) {
  Replica a(ring_, slow), b(ring_);
  a.start();
  b.start();
  const std::string scene = scene_of({b.address()}, b.address());
  const TsdfMap stale = make_model(6);
  const TsdfMap model = make_model(7, true);
  seed(b, scene, stale, "earlier-capture", 2 * kVoxel);
  seed(a, scene, model, "capture-a");

  set_ring({b.address()});
  ASSERT_TRUE(arriving_with_blocks(b, scene));
  a.stop();
  ASSERT_TRUE(eventually(
      [&] {
        v1::SceneInfo info;
        return get_scene(b.channel(), scene, &info).ok() && !info.capture_active();
      },
      10s));
  EXPECT_LT(b.scene(scene)->tsdf_block_count(), model.size());
  EXPECT_NE(viewer_status(b, scene).error_message().find(kArriving), std::string::npos);
  b.stop();
  b.start();
  ASSERT_TRUE(b.scene(scene));
  EXPECT_TRUE(b.scene(scene)->arriving()) << "the arrival must survive a restart";
  EXPECT_NE(viewer_status(b, scene).error_message().find(kArriving), std::string::npos);

  // What A stores was not touched by the handoff.
  a.start(false);
  EXPECT_EQ(difference(model, stored_blocks(a.server(), scene)), "");
  a.stop();
  a.start();
  ASSERT_TRUE(eventually([&] { return gone(a, scene); }, 30s));
  EXPECT_EQ(difference(model, stored_blocks(b.server(), scene)), "");
  EXPECT_FALSE(b.scene(scene)->arriving());
  EXPECT_EQ(b.scene(scene)->voxel_size(), kVoxel);
  EXPECT_EQ(viewer_status(b, scene).error_code(), grpc::StatusCode::OK);
  b.stop();
  b.start();
  EXPECT_EQ(difference(model, stored_blocks(b.server(), scene)), "");
  EXPECT_EQ(b.scene(scene)->voxel_size(), kVoxel);
}

// An arrival that no handoff continues is given up after --handoff-arrival-timeout: the scene
// is served as it is (viewers welcome and get the MC blocks of what arrived, captures too).
TEST_F(HandoffTest, AnAbandonedArrivalIsServedAfterTheTimeout) {
  Replica a(ring_, slow), b(ring_, [](ServerConfig& config) { config.handoff_arrival_timeout = 1s; });
  a.start();
  b.start();
  const std::string scene = scene_of({b.address()}, b.address());
  seed(a, scene, make_model(8), "capture-a");
  set_ring({b.address()});
  ASSERT_TRUE(arriving_with_blocks(b, scene));
  a.stop();
  ASSERT_TRUE(eventually([&] { return !b.scene(scene)->arriving(); }, 10s));
  EXPECT_EQ(viewer_status(b, scene).error_code(), grpc::StatusCode::OK);
  // What arrived (converted once, when the arrival was given up) is what viewers get.
  const TsdfMap arrived = stored_blocks(b.server(), scene);
  EXPECT_FALSE(arrived.empty());
  auto viewer = std::make_shared<Viewer>();
  viewer->open(b.channel(), scene);
  ASSERT_TRUE(viewer->welcome());
  ASSERT_TRUE(viewer->sync());
  EXPECT_EQ(difference(convert_model(arrived), viewer->model()), "");
  viewer->cancel();
  auto capture = std::make_shared<IngestClient>();
  capture->open(b.channel(), scene, "capture-b");
  EXPECT_TRUE(capture->welcome());
  capture->cancel();
}

// A handoff hello creates the scene at B: from then on (before its ClearScene, across a
// restart) B's viewers are told it is arriving, never welcomed into the empty scene.
TEST_F(HandoffTest, AViewerNeverSeesTheEmptySceneAHandoffCreates) {
  Replica b(ring_);
  b.start();
  set_ring({b.address()});
  const std::string scene = "created-by-handoff";
  ASSERT_TRUE(eventually([&] {
    auto [welcome, client] = ingest_hello(b, handoff_hello(scene, 42));
    if (!welcome) return false;
    const grpc::Status status = viewer_status(b, scene);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << status.error_message();
    EXPECT_NE(status.error_message().find(kArriving), std::string::npos) << status.error_message();
    client->cancel();
    return true;
  }));
  ASSERT_TRUE(b.scene(scene));
  EXPECT_TRUE(b.scene(scene)->arriving());
  b.stop();
  b.start();
  EXPECT_TRUE(b.scene(scene)->arriving());
  EXPECT_NE(viewer_status(b, scene).error_message().find(kArriving), std::string::npos);
}

// Hellos that are no handoff B may take: each gets its status, and B's copy, its revision and
// its viewers stay as they were.
TEST_F(HandoffTest, BadHandoffHellosChangeNothing) {
  Replica b(ring_);
  b.start();
  const std::string other = "127.0.0.1:1";
  set_ring({b.address(), other});
  const std::string scene = scene_of({b.address(), other}, b.address());
  const TsdfMap model = make_model(9);
  seed(b, scene, model, "capture");
  const uint64_t revision = b.scene(scene)->revision();

  auto status_of = [&](const v1::IngestHello& hello) {
    auto [welcome, client] = ingest_hello(b, hello);
    if (welcome) {
      client->cancel();
      return grpc::Status::OK;
    }
    return client->wait();
  };
  // A scene the ring gives to the other server: refused (once B has read the ring, the status
  // names that server), and not created here.
  const std::string elsewhere = scene_of({b.address(), other}, other);
  ASSERT_TRUE(eventually(
      [&] {
        const grpc::Status status = status_of(handoff_hello(elsewhere, 5));
        return status.error_code() == grpc::StatusCode::FAILED_PRECONDITION &&
               status.error_message().find(other) != std::string::npos;
      },
      10s));
  EXPECT_FALSE(b.scene(elsewhere));
  v1::IngestHello hello = handoff_hello(scene, revision + 1);
  hello.set_clears_scene(false);
  EXPECT_EQ(status_of(hello).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(status_of(handoff_hello(scene, 0)).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  hello = handoff_hello(scene, revision + 1);
  hello.mutable_handoff()->set_sender(std::string(300, 's'));
  EXPECT_EQ(status_of(hello).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // Not newer than the copy here: refused with the revision held.
  for (const uint64_t offered : {revision - 1, revision}) {
    auto [welcome, client] = ingest_hello(b, handoff_hello(scene, offered));
    EXPECT_FALSE(welcome);
    EXPECT_EQ(client->wait().error_code(), grpc::StatusCode::ALREADY_EXISTS);
    const auto& trailing = client->context().GetServerTrailingMetadata();
    const auto held = trailing.find("slamcast-scene-revision");
    ASSERT_NE(held, trailing.end());
    EXPECT_EQ(std::string(held->second.data(), held->second.size()), std::to_string(revision));
  }
  EXPECT_EQ(b.metric("slamcast_model_server_handoffs_declined_total"), 2.0);
  // A newer handoff must begin with ClearScene.
  {
    auto [welcome, client] = ingest_hello(b, handoff_hello(scene, revision + 1));
    ASSERT_TRUE(welcome);
    client->send_blocks(1, record_batches(make_model(10), 100)[0], codec::CodecId::kTsdfShuffleZstd);
    EXPECT_EQ(client->wait().error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  }
  // A server without a ring takes no handoffs.
  Replica lone(ring_);
  lone.start(false);
  {
    auto [welcome, client] = ingest_hello(lone, handoff_hello(scene, 5));
    EXPECT_FALSE(welcome);
    EXPECT_EQ(client->wait().error_code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_FALSE(lone.scene(scene));
  }

  EXPECT_EQ(difference(model, stored_blocks(b.server(), scene)), "");
  EXPECT_EQ(b.scene(scene)->revision(), revision);
  EXPECT_FALSE(b.scene(scene)->arriving());
  EXPECT_EQ(viewer_status(b, scene).error_code(), grpc::StatusCode::OK);
  // A plain hello with another voxel size is still refused; one announcing its clear is not.
  auto plain = std::make_shared<IngestClient>();
  plain->open(b.channel(), scene, "other-voxel", 2 * kVoxel, 8 * kVoxel);
  EXPECT_FALSE(plain->welcome());
  EXPECT_EQ(plain->wait().error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  v1::IngestHello clearing;
  clearing.set_scene_id(scene);
  clearing.set_source_id("migrated");
  clearing.set_voxel_size(2 * kVoxel);
  clearing.set_truncation_distance(8 * kVoxel);
  clearing.set_clears_scene(true);
  auto [welcome, migrated] = ingest_hello(b, clearing);
  ASSERT_TRUE(welcome);
  EXPECT_EQ(b.scene(scene)->voxel_size(), kVoxel) << "the voxel size changes with the clear, not the hello";
  migrated->send_clear(1);
  ASSERT_TRUE(migrated->wait_ack(1));
  EXPECT_EQ(b.scene(scene)->voxel_size(), 2 * kVoxel);
  EXPECT_EQ(b.scene(scene)->tsdf_block_count(), 0u);
  migrated->cancel();
}

// B admits Ingest only from the reconstruction's certificate: A's handoffs are refused
// (PERMISSION_DENIED), A keeps its copy and retries; once B admits model servers, the next
// attempt completes.
TEST_F(HandoffTest, AHandoffFromAnIdentityTheAllowListRefuses) {
  const CertificateAuthority ca;
  const Certificate server_cert = ca.issue("model-server-b");
  const Certificate client_cert = ca.issue("model-server-a");
  const std::string ca_file = files_.write("ca.pem", ca.cert_pem());
  const std::string b_cert = files_.write("b.crt", server_cert.cert_pem);
  const std::string b_key = files_.write("b.key", server_cert.key_pem);
  const std::string a_cert = files_.write("a.crt", client_cert.cert_pem);
  const std::string a_key = files_.write("a.key", client_cert.key_pem);
  auto mutual_tls = [&](std::vector<std::string> allow) {
    return [=](ServerConfig& config) {
      config.flags.server.tls_cert_file = b_cert;
      config.flags.server.tls_key_file = b_key;
      config.flags.server.tls_client_ca_file = ca_file;
      config.flags.server.tls_client_allow = allow;
    };
  };
  Replica a(ring_, [&](ServerConfig& config) {
    config.peer_tls.ca_file = ca_file;
    config.peer_tls.cert_file = a_cert;
    config.peer_tls.key_file = a_key;
  });
  Replica b(ring_);
  a.start();
  b.start(true, mutual_tls({"slamcast.v1.Ingest=cn:reconstruction"}));
  const std::string scene = scene_of({b.address()}, b.address());
  const TsdfMap model = make_model(11);
  seed(a, scene, model, "capture-a");

  set_ring({b.address()});
  ASSERT_TRUE(eventually(
      [&] {
        return b.metric("slamcast_tls_client_denied_total") >= 1.0 &&
               a.metric("slamcast_model_server_handoffs_failed_total") >= 1.0;
      },
      20s));
  EXPECT_FALSE(b.scene(scene));
  EXPECT_EQ(difference(model, stored_blocks(a.server(), scene)), "");
  EXPECT_EQ(a.metric("slamcast_model_server_copies_dropped_total"), 0.0);

  b.stop();
  b.start(true, mutual_tls({"slamcast.v1.Ingest=cn:reconstruction", "slamcast.v1.Ingest=cn:model-server-*"}));
  ASSERT_TRUE(eventually([&] { return gone(a, scene); }, 30s));
  EXPECT_EQ(difference(model, stored_blocks(b.server(), scene)), "");
}

}  // namespace
}  // namespace slamcast::test
