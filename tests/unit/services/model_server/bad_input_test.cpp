// Malformed messages, unknown scenes, oversized requests, corrupt payloads and sequence-number
// mistakes: each gets its status, and nothing stored changes.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <unistd.h>

#include <grpcpp/generic/generic_stub.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/auth.h"
#include "support.h"

namespace slamcast::test {
namespace {

class BadInputTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<model_server::ModelServer>(test_config());
    server_->start();
    channel_ = channel_to(server_->port());
    model_ = make_model(21);
    batches_ = record_batches(model_, 200);
    source_ = ingest(channel_, "scene", batches_);
    next_sequence_ = batches_.size() + 1;
    ASSERT_EQ(get_scene(channel_, "scene", &before_).error_code(), grpc::StatusCode::OK);
  }

  // The scene is as the fixture left it.
  void expect_unchanged() {
    v1::SceneInfo now;
    ASSERT_TRUE(get_scene(channel_, "scene", &now).ok());
    EXPECT_EQ(now.tsdf_blocks(), before_.tsdf_blocks());
    EXPECT_EQ(now.mc_blocks(), before_.mc_blocks());
    EXPECT_EQ(now.model_version(), before_.model_version());
    EXPECT_EQ(difference(model_, export_tsdf(channel_, "scene")), "");
  }

  grpc::Status explore_hello(const v1::ExploreHello& hello) {
    auto v = std::make_shared<Viewer>();
    v1::ExploreRequest request;
    *request.mutable_hello() = hello;
    v->send(request);
    auto stub = v1::Explore::NewStub(channel_);
    v->start([&](grpc::ClientContext* c, grpc::ClientBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* r) {
      stub->async()->Stream(c, r);
    });
    return v->wait();
  }

  std::unique_ptr<model_server::ModelServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  TsdfMap model_;
  std::vector<std::vector<uint8_t>> batches_;
  std::shared_ptr<IngestClient> source_;
  uint64_t next_sequence_ = 0;
  v1::SceneInfo before_;
};

TEST_F(BadInputTest, ExploreHellosThatCannotStartASession) {
  v1::ExploreHello hello;
  hello.set_scene_id("../etc");
  EXPECT_EQ(explore_hello(hello).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  hello.set_scene_id("");
  EXPECT_EQ(explore_hello(hello).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  hello.set_scene_id("nowhere");
  EXPECT_EQ(explore_hello(hello).error_code(), grpc::StatusCode::NOT_FOUND);
  hello.set_scene_id("scene");
  hello.set_preferred_codec(v1::BLOCK_CODEC_TSDF_ZSTD);
  EXPECT_EQ(explore_hello(hello).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  hello.set_preferred_codec(static_cast<v1::BlockCodec>(99));
  EXPECT_EQ(explore_hello(hello).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  hello.set_preferred_codec(v1::BLOCK_CODEC_UNSPECIFIED);
  hello.set_session_id(std::string(65, 'x'));
  EXPECT_EQ(explore_hello(hello).error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  // The first message must be the hello.
  auto v = std::make_shared<Viewer>();
  v1::ExploreRequest request;
  request.mutable_block_request()->set_max_blocks(1);
  v->send(request);
  auto stub = v1::Explore::NewStub(channel_);
  v->start([&](grpc::ClientContext* c, grpc::ClientBidiReactor<v1::ExploreRequest, v1::ExploreResponse>* r) {
    stub->async()->Stream(c, r);
  });
  EXPECT_EQ(v->wait().error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  expect_unchanged();
}

TEST_F(BadInputTest, BadRequestsInAHealthyCallGetErrorsAndTheCallGoesOn) {
  auto v = std::make_shared<Viewer>();
  v->open(channel_, "scene");
  const auto welcome = v->welcome();
  ASSERT_TRUE(welcome);
  const uint32_t limit = welcome->limits().max_blocks_per_request();
  EXPECT_EQ(limit, 4096u);

  auto error_of = [&](const std::optional<v1::ExploreResponse>& r) {
    EXPECT_TRUE(r && r->has_error());
    return r && r->has_error() ? r->error().code() : -1;
  };
  EXPECT_EQ(error_of(v->request(limit + 1)), static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED));
  EXPECT_EQ(error_of(v->request(0)), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_EQ(error_of(v->request(10, v1::REQUEST_STRATEGY_VISIBLE_FIRST)), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_EQ(error_of(v->request(10, static_cast<v1::RequestStrategy>(42))), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  v1::ViewFrustum view;  // no intrinsics, no pose
  EXPECT_EQ(error_of(v->request(10, v1::REQUEST_STRATEGY_VISIBLE_FIRST, &view)),
            static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  // None of these took blocks out of the session's set.
  const auto ok = v->request(limit);
  ASSERT_TRUE(ok && ok->has_blocks());
  EXPECT_EQ(ok->blocks().blocks().block_count(), welcome->pending_blocks());

  // Other bad messages: an Error, the call goes on.
  v1::ExploreRequest pose;
  pose.mutable_pose()->mutable_pose()->add_rotation(1.0f);  // not 9 values
  v->send(pose);
  v1::ExploreRequest reset;
  reset.mutable_reset()->set_request_id(3);  // no region
  v->send(reset);
  v1::ExploreRequest empty;
  v->send(empty);
  v1::ExploreRequest second_hello;
  second_hello.mutable_hello()->set_scene_id("scene");
  v->send(second_hello);
  EXPECT_TRUE(eventually([&] {
    size_t errors = 0;
    for (const auto& m : v->others()) errors += m.has_error() ? 1 : 0;
    return errors >= 8;
  }));
  ASSERT_TRUE(v->request(1));
  EXPECT_FALSE(v->ended());
  expect_unchanged();
}

TEST_F(BadInputTest, CorruptPayloadsEndTheIngestCallAndChangeNothing) {
  // Damage a decoder must notice (the format carries no checksum of its own: a change that
  // still decodes is data, and integrity in transit is TCP's and TLS's job): a zstd frame
  // magic in the body, and the batch magic.
  auto corrupt = batches_.front();
  const uint8_t zstd_magic[4] = {0x28, 0xb5, 0x2f, 0xfd};
  const auto frame = std::search(corrupt.begin() + 20, corrupt.end(), zstd_magic, zstd_magic + 4);
  ASSERT_NE(frame, corrupt.end());
  *frame ^= 0x01;
  auto bad_magic = batches_.front();
  bad_magic[0] ^= 0x20;
  auto truncated = batches_.front();
  truncated.resize(truncated.size() - 7);
  const auto mc_batch = codec::encode_mc_batch(codec::CodecId::kMcCompact, std::vector<BlockKey>{BlockKey(1, 2, 3)},
                                               std::vector<McBlock>{McBlock{}});

  struct Case {
    const char* name;
    std::vector<uint8_t> payload;
    codec::CodecId codec;
    std::optional<uint32_t> count;
  };
  const std::vector<Case> cases = {
      {"damaged zstd frame", corrupt, codec::CodecId::kTsdfShuffleZstd, std::nullopt},
      {"bad batch magic", bad_magic, codec::CodecId::kTsdfShuffleZstd, 200},
      {"truncated", truncated, codec::CodecId::kTsdfShuffleZstd, 200},
      {"wrong block count", batches_.front(), codec::CodecId::kTsdfShuffleZstd, 3},
      {"codec differs from payload", batches_.front(), codec::CodecId::kTsdfZstd, std::nullopt},
      {"MC codec", mc_batch, codec::CodecId::kMcCompact, std::nullopt},
      {"garbage", std::vector<uint8_t>(100, 0x42), codec::CodecId::kTsdfZstd, 1},
  };
  source_->cancel();
  source_->wait();
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    auto source = std::make_shared<IngestClient>();
    source->open(channel_, "scene");
    const auto welcome = source->welcome();
    ASSERT_TRUE(welcome);
    EXPECT_EQ(welcome->last_durable_sequence(), batches_.size());
    source->send_blocks(next_sequence_, c.payload, c.codec, c.count);
    EXPECT_EQ(source->wait().error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    expect_unchanged();
  }
}

TEST_F(BadInputTest, SequenceNumbersAreIdempotentAndGapsRefused) {
  // A resend of applied messages (after a reconnect) is acknowledged and ignored.
  source_->cancel();
  source_->wait();
  auto again = std::make_shared<IngestClient>();
  again->open(channel_, "scene");
  ASSERT_TRUE(again->welcome());
  const TsdfMap changed = make_model(22);
  const auto other = record_batches(changed, 200);
  again->send_blocks(1, other.front(), codec::CodecId::kTsdfShuffleZstd);  // same number, other content
  again->send_blocks(batches_.size(), other.front(), codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(again->wait_ack(batches_.size()));
  expect_unchanged();

  // The next number applies; a gap ends the call.
  again->send_blocks(next_sequence_, batches_.front(), codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(again->wait_ack(next_sequence_));
  v1::SceneInfo after;
  ASSERT_TRUE(get_scene(channel_, "scene", &after).ok());
  again->send_blocks(next_sequence_ + 5, batches_.front(), codec::CodecId::kTsdfShuffleZstd);
  EXPECT_EQ(again->wait().error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  v1::SceneInfo end;
  ASSERT_TRUE(get_scene(channel_, "scene", &end).ok());
  EXPECT_EQ(end.model_version(), after.model_version());

  // Sequence 0, and a second source while one streams.
  auto zero = std::make_shared<IngestClient>();
  zero->open(channel_, "scene");
  ASSERT_TRUE(zero->welcome());
  zero->send_end(0);
  EXPECT_EQ(zero->wait().error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  auto holder = std::make_shared<IngestClient>();
  holder->open(channel_, "scene", "capture-1");
  ASSERT_TRUE(holder->welcome());
  auto intruder = std::make_shared<IngestClient>();
  intruder->open(channel_, "scene", "capture-2");
  EXPECT_EQ(intruder->wait().error_code(), grpc::StatusCode::ALREADY_EXISTS);
  // The same source id replaces its earlier call (a reconnect), which ends ABORTED.
  auto replacement = std::make_shared<IngestClient>();
  replacement->open(channel_, "scene", "capture-1");
  ASSERT_TRUE(replacement->welcome());
  EXPECT_EQ(holder->wait().error_code(), grpc::StatusCode::ABORTED);
}

TEST_F(BadInputTest, IngestHellosThatCannotStart) {
  source_->cancel();
  source_->wait();
  struct Case {
    const char* name;
    std::string scene, source;
    float voxel, truncation;
    grpc::StatusCode code;
  };
  for (const Case& c : {Case{"bad scene id", ".hidden", "s", kVoxel, kTruncation, grpc::StatusCode::INVALID_ARGUMENT},
                        Case{"no source id", "scene", "", kVoxel, kTruncation, grpc::StatusCode::INVALID_ARGUMENT},
                        Case{"zero voxel", "scene", "s", 0.0f, kTruncation, grpc::StatusCode::INVALID_ARGUMENT},
                        Case{"nan truncation", "scene", "s", kVoxel, std::nanf(""), grpc::StatusCode::INVALID_ARGUMENT},
                        Case{"other voxel size", "scene", "s", 0.02f, kTruncation, grpc::StatusCode::FAILED_PRECONDITION}}) {
    SCOPED_TRACE(c.name);
    auto client = std::make_shared<IngestClient>();
    client->open(channel_, c.scene, c.source, c.voxel, c.truncation);
    EXPECT_EQ(client->wait().error_code(), c.code);
  }
  expect_unchanged();
}

// With --ingest-token-secret-file, an Ingest call needs a valid ingest token for its scene:
// every other token is refused with its code before the scene exists, and a valid one ingests.
TEST(IngestTokens, OnlyAnIngestTokenForTheSceneIngests) {
  const std::filesystem::path secret_file =
      std::filesystem::temp_directory_path() / ("slamcast-ingest-secret-" + std::to_string(::getpid()));
  const std::string secret_text = rpc::TokenSecret::generate();
  std::ofstream(secret_file) << secret_text << "\n";
  const rpc::TokenSecret secret(secret_text);
  const rpc::TokenSecret other_secret(rpc::TokenSecret::generate());

  model_server::ServerConfig config = test_config();
  config.ingest_token_secret_file = secret_file.string();
  model_server::ModelServer server(config);
  server.start();
  const auto channel = channel_to(server.port());
  const auto mint = [](const rpc::TokenSecret& with, const std::string& scene, rpc::Role role,
                       rpc::Clock::time_point issued = rpc::Clock::now()) {
    return rpc::mint_token(with, rpc::make_claims(scene, role, std::chrono::hours(1), issued));
  };
  struct Case {
    const char* name;
    std::string token;
    grpc::StatusCode code;
  };
  for (const Case& c : {Case{"no token", "", grpc::StatusCode::UNAUTHENTICATED},
                        Case{"not a token", "sc1.garbage", grpc::StatusCode::UNAUTHENTICATED},
                        Case{"other secret", mint(other_secret, "guarded", rpc::Role::kIngest), grpc::StatusCode::UNAUTHENTICATED},
                        Case{"expired", mint(secret, "guarded", rpc::Role::kIngest, rpc::Clock::now() - std::chrono::hours(2)),
                             grpc::StatusCode::UNAUTHENTICATED},
                        Case{"explore role", mint(secret, "guarded", rpc::Role::kExplore), grpc::StatusCode::PERMISSION_DENIED},
                        Case{"other scene", mint(secret, "elsewhere", rpc::Role::kIngest), grpc::StatusCode::PERMISSION_DENIED}}) {
    SCOPED_TRACE(c.name);
    auto client = std::make_shared<IngestClient>();
    client->open(channel, "guarded", "capture-1", kVoxel, kTruncation, c.token);
    const bool welcomed = client->welcome(std::chrono::seconds(5)).has_value();
    EXPECT_FALSE(welcomed) << "the call was welcomed";
    if (welcomed) client->cancel();
    const grpc::Status status = client->wait();
    EXPECT_EQ(status.error_code(), c.code) << status.error_message();
    EXPECT_NE(status.error_message().find("ingest token"), std::string::npos) << status.error_message();
  }
  v1::SceneInfo info;
  EXPECT_EQ(get_scene(channel, "guarded", &info).error_code(), grpc::StatusCode::NOT_FOUND);

  const TsdfMap model = make_model(5);
  const auto batches = record_batches(model, 100);
  for (const std::string& scene_claim : {std::string("guarded"), std::string("*")}) {
    SCOPED_TRACE(scene_claim);
    auto client = std::make_shared<IngestClient>();
    client->open(channel, "guarded", "capture-1", kVoxel, kTruncation, mint(secret, scene_claim, rpc::Role::kIngest));
    ASSERT_TRUE(client->welcome());
    uint64_t sequence = 1;
    for (const auto& batch : batches) client->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
    EXPECT_TRUE(client->wait_ack(sequence - 1));
    client->cancel();
    client->wait();
  }
  EXPECT_EQ(difference(model, export_tsdf(channel, "guarded")), "");
  server.shutdown();
  std::filesystem::remove(secret_file);

  // A secret file that cannot be read, or is too short, stops the server at start.
  model_server::ServerConfig missing = test_config();
  missing.ingest_token_secret_file = (std::filesystem::temp_directory_path() / "slamcast-no-such-secret").string();
  EXPECT_THROW(model_server::ModelServer{missing}, Error);
}

// Bytes that are no protobuf message at all: the call fails, the server carries on.
class RawCall : public rpc::ClientBidiStream<grpc::ByteBuffer, grpc::ByteBuffer> {
 protected:
  void on_message(grpc::ByteBuffer&) override {}
};

TEST_F(BadInputTest, UnparsableMessagesDoNotHurtTheServer) {
  grpc::GenericStub stub(channel_);
  for (const char* method : {"/slamcast.v1.Explore/Stream", "/slamcast.v1.Ingest/Stream"}) {
    SCOPED_TRACE(method);
    auto call = std::make_shared<RawCall>();
    const std::string garbage = "\xff\xff\xff\xff\x0f not a message";
    grpc::Slice slice(garbage);
    call->send(grpc::ByteBuffer(&slice, 1));
    call->start([&](grpc::ClientContext* c, grpc::ClientBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* r) {
      stub.PrepareBidiStreamingCall(c, method, {}, r);
    });
    // gRPC drops what it cannot parse; to the service the call ended before its hello.
    const auto status = call->wait_for(10s);
    ASSERT_TRUE(status);
    EXPECT_EQ(status->error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  }
  auto v = std::make_shared<Viewer>();
  v->open(channel_, "scene");
  ASSERT_TRUE(v->sync());
  EXPECT_EQ(difference(convert_model(model_), v->model()), "");
  expect_unchanged();
}

}  // namespace
}  // namespace slamcast::test
