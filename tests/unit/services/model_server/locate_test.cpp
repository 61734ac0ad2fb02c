// Viewers of a scene that moves between model servers (ingest.proto, step 8), and what a scene's
// data keeps of its capture (device name, last camera) across restarts and handoffs. Real
// servers on loopback: in-process model servers with data directories, the gateway in front
// of them, the client SDK as the viewer.

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <future>

#include "ring_fixture.h"
#include "slamcast/client/explore_client.h"
#include "slamcast/gateway/gateway.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/server.h"

namespace slamcast::test {
namespace {

constexpr const char* kArriving = "scene is arriving";
constexpr const char* kHeldElsewhere = "held by another model server";

// A TCP port that accepts connections (the kernel completes the handshake) and never answers:
// a model server that hangs.
class SilentPeer {
 public:
  SilentPeer() {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t size = sizeof address;
    if (fd_ < 0 || ::bind(fd_, reinterpret_cast<sockaddr*>(&address), size) != 0 || ::listen(fd_, 64) != 0 ||
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&address), &size) != 0) {
      throw std::runtime_error("cannot listen on a loopback port");
    }
    port_ = ntohs(address.sin_port);
  }
  ~SilentPeer() { ::close(fd_); }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }

 private:
  int fd_ = -1;
  int port_ = 0;
};

class LocateTest : public RingTest {
 protected:
  // A gateway routing by the ring file `ring` (re-read every 50 ms), with a token secret.
  void start_gateway(const std::string& ring) {
    secret_ = std::make_shared<rpc::TokenSecret>(rpc::TokenSecret::generate());
    gateway::GatewayOptions options;
    options.model_server = "file:" + ring;
    options.resolve_interval = 50ms;
    options.token_secret = secret_;
    gateway_ = std::make_unique<gateway::Gateway>(options, gateway_metrics_);
    rpc::ServerOptions server;
    server.listen = "127.0.0.1:0";
    server.announce = false;
    server.drain_timeout = 1s;
    runner_ = std::make_unique<rpc::ServerRunner>(server);
    gateway_->add_to(*runner_);
    runner_->start();
  }
  void TearDown() override {
    runner_.reset();
    gateway_.reset();
  }

  // A viewer through the gateway that retries quickly.
  client::ExploreOptions viewer_options(const std::string& scene) const {
    client::ExploreOptions options;
    options.channel.target = runner_->address();
    options.channel.bearer_token = rpc::mint_token(*secret_, rpc::make_claims(scene, rpc::Role::kExplore, 1h));
    options.scene = scene;
    options.client_name = "locate-test";
    options.backoff = {20ms, 200ms, 2.0, 0.2};
    options.start_timeout = 30s;
    return options;
  }

  // Waits until the gateway routes `scene` to `replica` (a viewer's hello there is answered by
  // its locator: the lookup counter of `answer` moves).
  static bool answered_at(Replica& replica, const std::string& answer) {
    return replica.metric("slamcast_model_server_scene_lookups_total", "answer=\"" + answer + "\"") > 0;
  }

  rpc::Metrics gateway_metrics_;
  std::shared_ptr<rpc::TokenSecret> secret_;
  std::unique_ptr<gateway::Gateway> gateway_;
  std::unique_ptr<rpc::ServerRunner> runner_;
  const std::string holder_ring_ = files_.path() + "/holder-ring";
};

// The gateway and B see the new ring {A, B}, which gives the scene to B; A, the holder, still
// reads the old one ({A}) and does not hand it off yet. A viewer through the gateway lands on
// B, which asks A (FindScene) and tells the viewer to retry; once A sees the ring change, its
// handoff moves the scene and the same viewer connects and gets the whole model. A scene
// nobody holds is still NOT_FOUND, quickly.
TEST_F(LocateTest, AViewerAtTheNewOwnerWaitsForTheHandoffToBegin) {
  Replica a(holder_ring_), b(ring_);
  a.start();
  b.start();
  write_ring(holder_ring_, {a.address()});
  const std::string scene = scene_of({a.address(), b.address()}, b.address());
  const TsdfMap model = make_model(21);
  seed(a, scene, model, "capture-a");
  set_ring({a.address(), b.address()});
  start_gateway(ring_);  // reads the ring before it serves
  // Once B has read the ring, its viewers of the scene are told to retry.
  ASSERT_TRUE(eventually(
      [&] {
        const grpc::Status status = viewer_status(b, scene);
        return status.error_code() == grpc::StatusCode::UNAVAILABLE &&
               status.error_message().find(kHeldElsewhere) != std::string::npos;
      },
      10s));
  EXPECT_TRUE(answered_at(b, "held_elsewhere"));

  client::ExploreClient viewer(viewer_options(scene));
  auto started = std::async(std::launch::async, [&] { viewer.start(); });
  ASSERT_TRUE(eventually([&] { return viewer.status().last_error.find(kHeldElsewhere) != std::string::npos; }, 10s))
      << viewer.status().last_error;
  EXPECT_EQ(viewer.status().connects, 0u);
  EXPECT_TRUE(a.scene(scene)) << "A handed the scene off by a ring it has not read";
  // Asked by the owner, A prefers the scene, but its ring still gives it to A: it stays.
  EXPECT_EQ(a.metric("slamcast_model_server_handoffs_started_total"), 0.0);

  // A scene nobody holds (B's): NOT_FOUND through the gateway within a round trip to A.
  {
    const auto begin = std::chrono::steady_clock::now();
    client::ExploreClient unknown(viewer_options(scene_of({a.address(), b.address()}, b.address(), "nobody-")));
    try {
      unknown.start();
      ADD_FAILURE() << "a scene nobody holds was welcomed";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kNotFound) << e.what();
      EXPECT_NE(std::string(e.what()).find("1 other model servers it asked that answered"), std::string::npos)
          << e.what();
    }
    EXPECT_LT(std::chrono::steady_clock::now() - begin, 3s);
  }

  write_ring(holder_ring_, {a.address(), b.address()});
  ASSERT_EQ(started.wait_for(30s), std::future_status::ready);
  started.get();
  ASSERT_TRUE(viewer.wait_complete(30s));
  EXPECT_TRUE(gone(a, scene));
  EXPECT_EQ(difference(convert_model(model), viewer.model().blocks()), "");
  EXPECT_EQ(difference(model, stored_blocks(b.server(), scene)), "");
  viewer.stop();
}

// Scale-in: A leaves the ring (A and the gateway read {B}) holding two scenes. B, whose ring
// never held A, cannot ask it, but A announced both handoffs: while the first one streams,
// viewers of the second are told it is arriving, not NOT_FOUND; after both, they get the
// whole model.
TEST_F(LocateTest, AnnouncedHandoffsOfALeavingServerKeepViewersWaiting) {
  Replica a(ring_, [](model_server::ServerConfig& config) {
    config.handoff_max_bytes_per_second = 600 << 10;  // about 2 s per model
    config.handoff_batch_blocks = 40;
  });
  Replica b(holder_ring_);
  a.start();
  b.start();
  write_ring(holder_ring_, {b.address()});
  set_ring({a.address()});
  const std::string first = "leaving-0";
  const std::string second = "leaving-1";
  const TsdfMap first_model = make_model(22);
  const TsdfMap second_model = make_model(23, true);
  seed(a, first, first_model, "capture-1");
  seed(a, second, second_model, "capture-2");
  start_gateway(ring_);

  set_ring({b.address()});
  // One handoff streams (the first attempt may find B still on the old ring: then the other
  // scene goes first), the other scene waits for it.
  std::string streaming;
  ASSERT_TRUE(eventually(
      [&] {
        for (const auto& id : {first, second}) {
          const auto s = b.scene(id);
          if (s && s->arriving() && s->tsdf_block_count() > 0) streaming = id;
        }
        return !streaming.empty();
      },
      20s));
  const std::string waiting = streaming == first ? second : first;
  ASSERT_FALSE(b.scene(waiting)) << "the handoffs ran at once, not one after the other";
  const grpc::Status status = viewer_status(b, waiting);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << status.error_message();
  EXPECT_NE(status.error_message().find(kArriving), std::string::npos) << status.error_message();
  EXPECT_GE(b.metric("slamcast_model_server_scene_lookups_total", "answer=\"arriving\""), 1.0);

  client::ExploreClient viewer(viewer_options(waiting));
  viewer.start();  // retried until the scene is there
  ASSERT_TRUE(viewer.wait_complete(30s));
  EXPECT_EQ(difference(convert_model(waiting == first ? first_model : second_model), viewer.model().blocks()), "");
  ASSERT_TRUE(eventually([&] { return gone(a, first) && gone(a, second); }, 30s));
  EXPECT_EQ(difference(first_model, stored_blocks(b.server(), first)), "");
  EXPECT_EQ(difference(second_model, stored_blocks(b.server(), second)), "");
  EXPECT_EQ(b.metric("slamcast_model_server_scene_lookups_total", "answer=\"not_found\""), 0.0);
  viewer.stop();
}

// B's ring loses A ({A, B} -> {B}), A's own ring still gives A the scene (it has not read the
// change, so it announces nothing): B still asks A, which left its ring a moment ago, and its
// viewers are told to retry rather than NOT_FOUND.
TEST_F(LocateTest, AServerThatJustLeftTheRingIsStillAsked) {
  Replica a(holder_ring_), b(ring_);
  a.start();
  b.start();
  write_ring(holder_ring_, {a.address()});
  set_ring({a.address(), b.address()});
  const std::string scene = "left-behind";
  seed(a, scene, make_model(26), "capture-a");
  // A scene that A owns in {A, B}, into which a capture streams at B (so B keeps it): B owns
  // it once it has read {B}.
  const std::string probe = scene_of({a.address(), b.address()}, a.address(), "probe-");
  auto capture = std::make_shared<IngestClient>();
  capture->open(b.channel(), probe, "capture-b");
  ASSERT_TRUE(capture->welcome());
  capture->send_blocks(1, record_batches(make_model(27), 1000)[0], codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(capture->wait_ack(1));
  auto b_owns_probe = [&] {
    v1::FindSceneResponse response;
    grpc::ClientContext context;
    v1::FindSceneRequest request;
    request.set_scene_id(probe);
    return v1::Ingest::NewStub(b.channel())->FindScene(&context, request, &response).ok() && response.owned();
  };
  ASSERT_TRUE(eventually([&] { return viewer_status(b, scene).error_message().find(kHeldElsewhere) != std::string::npos; }));
  ASSERT_FALSE(b_owns_probe());

  set_ring({b.address()});
  ASSERT_TRUE(eventually(b_owns_probe));
  std::this_thread::sleep_for(1100ms);  // the answer from before the change is kept for 1 s
  const double held = b.metric("slamcast_model_server_scene_lookups_total", "answer=\"held_elsewhere\"");
  const grpc::Status status = viewer_status(b, scene);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << status.error_message();
  EXPECT_NE(status.error_message().find(kHeldElsewhere), std::string::npos) << status.error_message();
  EXPECT_GT(b.metric("slamcast_model_server_scene_lookups_total", "answer=\"held_elsewhere\""), held)
      << "B did not ask again";
  EXPECT_EQ(b.metric("slamcast_model_server_scene_lookups_total", "answer=\"not_found\""), 0.0);
  EXPECT_TRUE(a.scene(scene));
  capture->cancel();
}

// Peer queries that are malformed, unauthenticated or to a server that hangs: clear statuses,
// nothing stored changes, a viewer of an unknown scene waits at most the query deadline.
TEST_F(LocateTest, BadPeerQueriesAndAPeerThatHangs) {
  const std::string secret = rpc::TokenSecret::generate();
  const std::string secret_file = files_.write("ingest.secret", secret);
  const SilentPeer silent;
  Replica b(ring_, [&](model_server::ServerConfig& config) { config.ingest_token_secret_file = secret_file; });
  b.start();
  set_ring({b.address(), silent.address()});
  const rpc::TokenSecret key(secret);
  const std::string any_scene = rpc::mint_token(key, rpc::make_claims("*", rpc::Role::kIngest, 1h));
  const std::string held = scene_of({b.address(), silent.address()}, b.address(), "held-");
  {
    auto client = std::make_shared<IngestClient>();
    client->open(b.channel(), held, "capture", kVoxel, kTruncation, any_scene);
    ASSERT_TRUE(client->welcome());
    client->send_blocks(1, record_batches(make_model(24), 1000)[0], codec::CodecId::kTsdfShuffleZstd);
    client->send_end(2);
    ASSERT_TRUE(client->wait_ack(2));
    client->writes_done();
    ASSERT_TRUE(client->wait().ok());
  }
  auto stub = v1::Ingest::NewStub(b.channel());
  auto find = [&](const std::string& scene, const std::string& token, v1::FindSceneResponse* response) {
    grpc::ClientContext context;
    if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
    v1::FindSceneRequest request;
    request.set_scene_id(scene);
    return stub->FindScene(&context, request, response);
  };
  v1::FindSceneResponse response;
  ASSERT_TRUE(eventually([&] { return find(held, any_scene, &response).ok() && response.owned(); }))
      << "B does not own the scene once it has read the ring";
  EXPECT_TRUE(response.held());
  EXPECT_EQ(response.revision(), b.scene(held)->revision());
  EXPECT_EQ(response.tsdf_blocks(), b.scene(held)->tsdf_block_count());
  response.Clear();
  ASSERT_TRUE(find("unknown-scene", any_scene, &response).ok());
  EXPECT_FALSE(response.held());
  EXPECT_EQ(find("", any_scene, &response).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(find("no/slashes", any_scene, &response).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(find(held, "", &response).error_code(), grpc::StatusCode::UNAUTHENTICATED);
  const std::string other_scene = rpc::mint_token(key, rpc::make_claims("other", rpc::Role::kIngest, 1h));
  EXPECT_EQ(find(held, other_scene, &response).error_code(), grpc::StatusCode::PERMISSION_DENIED);

  auto announce = [&](const v1::AnnounceHandoffsRequest& request, const std::string& token) {
    grpc::ClientContext context;
    if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
    v1::AnnounceHandoffsResponse reply;
    return stub->AnnounceHandoffs(&context, request, &reply);
  };
  v1::AnnounceHandoffsRequest good;
  good.set_sender("127.0.0.1:1");
  good.set_valid_for_ms(60000);
  auto* handoff = good.add_handoffs();
  handoff->set_scene_id("announced");
  handoff->set_revision(7);
  std::vector<std::pair<std::string, v1::AnnounceHandoffsRequest>> bad;
  bad.emplace_back("no sender", good);
  bad.back().second.clear_sender();
  bad.emplace_back("long sender", good);
  bad.back().second.set_sender(std::string(300, 's'));
  bad.emplace_back("no handoffs", good);
  bad.back().second.clear_handoffs();
  bad.emplace_back("revision 0", good);
  bad.back().second.mutable_handoffs(0)->set_revision(0);
  bad.emplace_back("bad scene id", good);
  bad.back().second.mutable_handoffs(0)->set_scene_id("../etc");
  bad.emplace_back("valid for 0 ms", good);
  bad.back().second.set_valid_for_ms(0);
  bad.emplace_back("valid for a day", good);
  bad.back().second.set_valid_for_ms(86400000);
  bad.emplace_back("too many", good);
  for (int i = 0; i < 10001; ++i) {
    auto* more = bad.back().second.add_handoffs();
    more->set_scene_id("many-" + std::to_string(i));
    more->set_revision(1);
  }
  for (const auto& [what, request] : bad) {
    EXPECT_EQ(announce(request, any_scene).error_code(), grpc::StatusCode::INVALID_ARGUMENT) << what;
  }
  EXPECT_EQ(announce(good, "").error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(announce(good, other_scene).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  // None of them was taken: a viewer of "announced" is not told to wait for it...
  const auto begin = std::chrono::steady_clock::now();
  const grpc::Status unknown = viewer_status(b, "announced");
  const auto waited = std::chrono::steady_clock::now() - begin;
  EXPECT_EQ(unknown.error_code(), grpc::StatusCode::NOT_FOUND) << unknown.error_message();
  // ...and the peer that hangs costs it the query deadline, no more (plus scheduling).
  EXPECT_NE(unknown.error_message().find("1 did not answer within 500 ms"), std::string::npos)
      << unknown.error_message();
  EXPECT_LT(waited, 3s);
  EXPECT_GE(b.metric("slamcast_model_server_peer_queries_failed_total"), 1.0);
  // The good one is.
  ASSERT_TRUE(announce(good, any_scene).ok());
  const grpc::Status announced = viewer_status(b, "announced");
  EXPECT_EQ(announced.error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_NE(announced.error_message().find(kArriving), std::string::npos) << announced.error_message();
  EXPECT_EQ(viewer_status(b, held).error_code(), grpc::StatusCode::OK);

  // A server without a ring takes no announcements (and still answers FindScene).
  Replica lone(ring_);
  lone.start(false);
  auto lone_stub = v1::Ingest::NewStub(lone.channel());
  grpc::ClientContext context;
  v1::AnnounceHandoffsResponse reply;
  EXPECT_EQ(lone_stub->AnnounceHandoffs(&context, good, &reply).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(viewer_status(lone, "announced").error_code(), grpc::StatusCode::NOT_FOUND);
}

// The capture's device name and last camera are kept with the scene's data: A is restarted
// after the capture, then hands the scene to B; B's viewers see the capture camera (its name,
// pose and intrinsics; not live), also after B's own restart.
TEST_F(LocateTest, DeviceNameAndCameraSurviveARestartAndTravelWithTheHandoff) {
  Replica a(ring_), b(ring_);
  a.start();
  b.start();
  set_ring({a.address()});
  const std::string scene = scene_of({b.address()}, b.address());
  v1::IngestRequest update;
  auto* camera = update.mutable_camera();
  camera->mutable_pose()->mutable_translation()->set_x(0.25f);
  camera->mutable_pose()->mutable_translation()->set_z(-1.5f);
  for (const float r : {1.0f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f, 1.0f}) camera->mutable_pose()->add_rotation(r);
  camera->mutable_intrinsics()->set_width(640);
  camera->mutable_intrinsics()->set_height(480);
  camera->mutable_intrinsics()->set_fx(525.0f);
  camera->mutable_intrinsics()->set_fy(525.0f);
  camera->mutable_intrinsics()->set_cx(319.5f);
  camera->mutable_intrinsics()->set_cy(239.5f);
  camera->set_tracking(v1::TRACKING_STATE_TRACKING);
  camera->set_timestamp(12.5);
  // The capture camera as a viewer on `replica` sees it (nullopt: not listed).
  auto seen_camera = [](Replica& replica, const std::string& id) -> std::optional<v1::Peer> {
    auto viewer = std::make_shared<Viewer>();
    viewer->open(replica.channel(), id);
    if (!viewer->welcome()) return std::nullopt;
    const auto peers = viewer->wait_other(
        [](const v1::ExploreResponse& m) {
          if (!m.has_peers()) return false;
          for (const auto& p : m.peers().peers()) {
            if (p.kind() == v1::PEER_KIND_CAPTURE_CAMERA) return true;
          }
          return false;
        },
        3s);
    viewer->cancel();
    if (!peers) return std::nullopt;
    for (const auto& p : peers->peers().peers()) {
      if (p.kind() == v1::PEER_KIND_CAPTURE_CAMERA) return p;
    }
    return std::nullopt;
  };
  auto expect_camera = [&](const std::optional<v1::Peer>& peer, bool live) {
    ASSERT_TRUE(peer) << "no capture camera listed";
    EXPECT_EQ(peer->name(), "test capture");
    EXPECT_EQ(peer->live(), live);
    EXPECT_EQ(peer->pose().translation().x(), 0.25f);
    EXPECT_EQ(peer->pose().translation().z(), -1.5f);
    EXPECT_EQ(peer->intrinsics().width(), 640u);
    EXPECT_EQ(peer->intrinsics().fx(), 525.0f);
    EXPECT_EQ(peer->tracking(), v1::TRACKING_STATE_TRACKING);
    EXPECT_EQ(peer->timestamp(), 12.5);
  };
  const TsdfMap model = make_model(25);
  seed(a, scene, model, "capture-a", kVoxel, [&](IngestClient& source) {
    source.send(update);
    expect_camera(seen_camera(a, scene), true);
  });
  expect_camera(seen_camera(a, scene), false);

  a.stop();
  a.start();
  v1::SceneInfo info;
  ASSERT_TRUE(get_scene(a.channel(), scene, &info).ok());
  EXPECT_EQ(info.device_name(), "test capture");
  expect_camera(seen_camera(a, scene), false);

  set_ring({b.address()});
  ASSERT_TRUE(eventually([&] { return gone(a, scene); }, 30s));
  ASSERT_TRUE(get_scene(b.channel(), scene, &info).ok());
  EXPECT_EQ(info.device_name(), "test capture");
  expect_camera(seen_camera(b, scene), false);
  b.stop();
  b.start();
  ASSERT_TRUE(get_scene(b.channel(), scene, &info).ok());
  EXPECT_EQ(info.device_name(), "test capture");
  expect_camera(seen_camera(b, scene), false);
  EXPECT_EQ(difference(model, stored_blocks(b.server(), scene)), "");
}

}  // namespace
}  // namespace slamcast::test
