#include <gtest/gtest.h>

#include <chrono>
#include <string>

#include "pipe_service.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/client.h"
#include "slamcast/rpc/server.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

using namespace std::chrono_literals;

const TokenSecret& secret() {
  static const TokenSecret s(std::string(32, 'k'));
  return s;
}
const TokenSecret& other_secret() {
  static const TokenSecret s(std::string(32, 'o'));
  return s;
}

const Clock::time_point kNow = Clock::time_point(std::chrono::seconds(1'800'000'000));

std::string token_for(const std::string& scene, Role role, std::chrono::seconds ttl = 3600s,
                      Clock::time_point now = kNow) {
  return mint_token(secret(), make_claims(scene, role, ttl, now));
}

// Replaces the character at `index` by another one of the base64url alphabet.
std::string flip(std::string token, size_t index) {
  token[index] = token[index] == 'A' ? 'B' : 'A';
  return token;
}

TEST(Auth, MintAndVerifyRoundTrip) {
  const TokenClaims claims = make_claims("lab-1", Role::kCapture, 600s, kNow);
  EXPECT_EQ(claims.token_id.size(), 24u);
  const std::string token = mint_token(secret(), claims);
  EXPECT_EQ(token.rfind("sc1.", 0), 0u);
  const TokenCheck check = verify_token(secret(), token, kNow + 10s);
  ASSERT_TRUE(check.ok()) << to_string(check.error);
  EXPECT_EQ(check.claims->scene, "lab-1");
  EXPECT_EQ(check.claims->role, Role::kCapture);
  EXPECT_EQ(check.claims->issued_at, kNow);
  EXPECT_EQ(check.claims->expires_at, kNow + 600s);
  EXPECT_EQ(check.claims->token_id, claims.token_id);
  EXPECT_NE(make_claims("lab-1", Role::kCapture, 600s, kNow).token_id, claims.token_id);
}

TEST(Auth, Missing) { EXPECT_EQ(verify_token(secret(), "", kNow).error, TokenError::kMissing); }

TEST(Auth, Malformed) {
  const std::string good = token_for("lab", Role::kExplore);
  const size_t last_dot = good.rfind('.');
  for (const std::string& bad : {std::string("garbage"), std::string("sc1.abc"), std::string("sc2") + good.substr(3),
                                 good.substr(0, last_dot), good.substr(0, good.size() - 1),
                                 good + "A", good + "=", std::string("sc1..") + good.substr(last_dot + 1),
                                 good.substr(0, last_dot) + ".!!!!", std::string(2000, 'a'),
                                 good.substr(0, 4) + "a.b" + good.substr(last_dot)}) {
    EXPECT_EQ(verify_token(secret(), bad, kNow).error, TokenError::kMalformed) << bad;
  }
}

TEST(Auth, NonCanonicalBase64IsMalformed) {
  const std::string good = token_for("lab", Role::kExplore);
  // 32 signature bytes = 43 characters whose last one carries 4 unused bits.
  std::string sig_tail = good;
  char& last = sig_tail.back();
  const std::string alphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_";
  ASSERT_EQ(alphabet.find(last) & 3, 0u) << "the two unused bits of a canonical encoding are zero";
  last = alphabet[alphabet.find(last) ^ 1];
  EXPECT_EQ(verify_token(secret(), sig_tail, kNow).error, TokenError::kMalformed);
}

TEST(Auth, BadSignature) {
  const std::string good = token_for("lab", Role::kExplore);
  EXPECT_EQ(verify_token(other_secret(), good, kNow).error, TokenError::kBadSignature);
  // Any change to the payload breaks the signature.
  for (size_t i = 4; i < good.rfind('.'); i += 3) {
    const TokenCheck check = verify_token(secret(), flip(good, i), kNow);
    EXPECT_TRUE(check.error == TokenError::kBadSignature || check.error == TokenError::kMalformed) << i;
    EXPECT_FALSE(check.ok());
  }
  // A different signature of the right shape.
  const std::string forged = good.substr(0, good.rfind('.') + 1) + std::string(42, 'A') + "A";
  EXPECT_EQ(verify_token(secret(), forged, kNow).error, TokenError::kBadSignature);
  // The payload of another token with this token's signature.
  const std::string other = token_for("lab", Role::kAdmin);
  const std::string spliced = other.substr(0, other.rfind('.')) + good.substr(good.rfind('.'));
  EXPECT_EQ(verify_token(secret(), spliced, kNow).error, TokenError::kBadSignature);
}

TEST(Auth, Expired) {
  const std::string token = token_for("lab", Role::kExplore, 60s);
  EXPECT_TRUE(verify_token(secret(), token, kNow + 59s).ok());
  EXPECT_EQ(verify_token(secret(), token, kNow + 60s).error, TokenError::kExpired);
  EXPECT_EQ(verify_token(secret(), token, kNow + 3600s).error, TokenError::kExpired);
}

TEST(Auth, IssuedInTheFuture) {
  const std::string token = token_for("lab", Role::kExplore, 3600s, kNow + 600s);
  EXPECT_EQ(verify_token(secret(), token, kNow).error, TokenError::kNotYetValid);
  EXPECT_TRUE(verify_token(secret(), token, kNow + 550s).ok()) << "within the clock skew";
}

TEST(Auth, WrongSceneAndRole) {
  const std::string token = token_for("lab", Role::kExplore);
  EXPECT_TRUE(verify_token_for(secret(), token, "lab", {Role::kExplore}, kNow).ok());
  EXPECT_EQ(verify_token_for(secret(), token, "kitchen", {Role::kExplore}, kNow).error, TokenError::kWrongScene);
  EXPECT_EQ(verify_token_for(secret(), token, "", {Role::kExplore}, kNow).error, TokenError::kWrongScene);
  EXPECT_EQ(verify_token_for(secret(), token, "lab", {Role::kCapture}, kNow).error, TokenError::kWrongRole);
  EXPECT_TRUE(verify_token_for(secret(), token, "lab", {Role::kCapture, Role::kExplore}, kNow).ok());
  EXPECT_TRUE(verify_token_for(secret(), token, std::nullopt, {Role::kExplore}, kNow).ok());
  // Signature and expiry are checked before scene and role.
  EXPECT_EQ(verify_token_for(secret(), token, "kitchen", {Role::kCapture}, kNow + 7200s).error, TokenError::kExpired);
}

TEST(Auth, WildcardScene) {
  const std::string token = token_for("*", Role::kAdmin);
  EXPECT_TRUE(verify_token_for(secret(), token, "any-scene", {Role::kAdmin}, kNow).ok());
  EXPECT_EQ(verify_token_for(secret(), token, "any-scene", {Role::kExplore}, kNow).error, TokenError::kWrongRole);
}

TEST(Auth, StatusCodes) {
  for (TokenError e : {TokenError::kMissing, TokenError::kMalformed, TokenError::kBadSignature, TokenError::kExpired,
                       TokenError::kNotYetValid}) {
    EXPECT_EQ(to_grpc_code(e), grpc::StatusCode::UNAUTHENTICATED) << to_string(e);
  }
  EXPECT_EQ(to_grpc_code(TokenError::kWrongScene), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(to_grpc_code(TokenError::kWrongRole), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(to_status(TokenError::kExpired).error_message(), "token expired");
}

TEST(Auth, SecretsAndClaimsAreValidated) {
  EXPECT_THROW(TokenSecret("short"), Error);
  EXPECT_THROW(make_claims("bad scene", Role::kExplore, 60s), Error);
  EXPECT_THROW(make_claims("lab", Role::kExplore, 0s), Error);
  const std::string generated = TokenSecret::generate();
  EXPECT_EQ(generated.size(), 64u);
  EXPECT_NE(generated, TokenSecret::generate());
  test::TempDir dir;
  const TokenSecret from_file = TokenSecret::from_file(dir.write("secret", generated + "\n\n"));
  EXPECT_EQ(from_file.bytes(), generated);
  EXPECT_THROW(TokenSecret::from_file(dir.write("short", "abc\n")), Error);
  EXPECT_THROW(TokenSecret::from_file(dir.path() + "/missing"), Error);
}

TEST(Auth, Roles) {
  for (Role role : {Role::kCapture, Role::kExplore, Role::kIngest, Role::kAdmin}) {
    EXPECT_EQ(parse_role(to_string(role)), role);
  }
  EXPECT_FALSE(parse_role("root").has_value());
}

// The whole path: a channel that attaches the token, a server that reads and checks it.
class AuthCallTest : public ::testing::Test {
 protected:
  void SetUp() override {
    service_.require_tokens(secret());
    ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.announce = false;
    server_ = std::make_unique<ServerRunner>(options);
    server_->add_service(&service_, test::Pipe::service_full_name());
    server_->start();
  }

  grpc::Status ping(const std::string& token, const std::string& scene, std::string* seen = nullptr) {
    ChannelOptions options;
    options.target = "127.0.0.1:" + std::to_string(server_->port());
    options.bearer_token = token;
    auto stub = test::Pipe::NewStub(make_channel(options));
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + 10s);
    test::Chunk request, response;
    request.set_data(scene);
    const grpc::Status status = stub->Ping(&context, request, &response);
    if (seen != nullptr) *seen = response.data();
    return status;
  }

  test::PipeService service_;
  std::unique_ptr<ServerRunner> server_;
};

TEST_F(AuthCallTest, EveryFailureCaseOverTheWire) {
  const Clock::time_point now = Clock::now();
  const std::string good = mint_token(secret(), make_claims("lab", Role::kExplore, 600s, now));
  std::string seen;
  EXPECT_TRUE(ping(good, "lab", &seen).ok());
  EXPECT_EQ(seen, good) << "the server sees the token the channel attached";
  EXPECT_EQ(ping("", "lab").error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(ping("not-a-token", "lab").error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(ping(mint_token(other_secret(), make_claims("lab", Role::kExplore, 600s, now)), "lab").error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(ping(mint_token(secret(), make_claims("lab", Role::kExplore, 60s, now - 120s)), "lab").error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(ping(good, "kitchen").error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(ping(mint_token(secret(), make_claims("lab", Role::kCapture, 600s, now)), "lab").error_code(),
            grpc::StatusCode::PERMISSION_DENIED);
  const grpc::Status expired = ping(mint_token(secret(), make_claims("lab", Role::kExplore, 1s, now - 5s)), "lab");
  EXPECT_EQ(expired.error_message(), "token expired");
}

TEST_F(AuthCallTest, PerCallTokenWinsOverTheChannelToken) {
  const std::string channel_token = mint_token(secret(), make_claims("lab", Role::kExplore, 600s));
  const std::string call_token = mint_token(secret(), make_claims("kitchen", Role::kExplore, 600s));
  ChannelOptions options;
  options.target = "127.0.0.1:" + std::to_string(server_->port());
  options.bearer_token = channel_token;
  auto stub = test::Pipe::NewStub(make_channel(options));
  grpc::ClientContext context;
  add_bearer_token(context, call_token);
  test::Chunk request, response;
  request.set_data("kitchen");
  ASSERT_TRUE(stub->Ping(&context, request, &response).ok());
  EXPECT_EQ(response.data(), call_token);
}

}  // namespace
}  // namespace slamcast::rpc
