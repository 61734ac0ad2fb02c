#pragma once
// Bearer tokens signed with a shared secret (HMAC-SHA256, OpenSSL).
//
// A token is "sc1.<payload>.<signature>": payload and signature are unpadded base64url; the
// payload is "<scene>|<role>|<issued-at>|<expires-at>|<token id>" (times in Unix seconds, id of
// 24 hex digits); the signature is HMAC-SHA256(secret, "sc1.<payload>"), compared in constant
// time. Scene "*" grants every scene (operators' tokens). Clients send it as the metadata entry
// "authorization: Bearer <token>".
//
// Checks run in this order, and their failures map to gRPC codes as follows:
//   missing, malformed, bad signature, expired, not yet valid -> UNAUTHENTICATED
//   wrong scene, wrong role                                   -> PERMISSION_DENIED
// A token is checked when a call starts; a stream outliving its token is not cut.

#include <chrono>
#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>

#include <grpcpp/server_context.h>
#include <grpcpp/support/status.h>

#include "slamcast/core/error.h"

namespace slamcast::rpc {

enum class Role { kCapture, kExplore, kIngest, kAdmin };

std::string_view to_string(Role role);
// "capture", "explore", "ingest", "admin"; nullopt for anything else.
std::optional<Role> parse_role(std::string_view name);

using Clock = std::chrono::system_clock;

struct TokenClaims {
  std::string scene;  // a scene id, or "*" for every scene
  Role role = Role::kExplore;
  Clock::time_point issued_at;   // whole seconds
  Clock::time_point expires_at;  // whole seconds
  std::string token_id;          // 24 hex digits, random
};

enum class TokenError {
  kMissing,       // no token at all
  kMalformed,     // not a token of this format
  kBadSignature,  // signed with another secret, or altered
  kExpired,       // now >= expires_at
  kNotYetValid,   // issued_at lies in the future (beyond the allowed clock skew)
  kWrongScene,    // valid, but for another scene
  kWrongRole,     // valid, but for another role
};

std::string_view to_string(TokenError error);
grpc::StatusCode to_grpc_code(TokenError error);
grpc::Status to_status(TokenError error);

// The shared secret: at least 32 bytes.
class TokenSecret {
 public:
  static constexpr size_t kMinBytes = 32;

  // Throws Error(kInvalidArgument) when the secret is too short.
  explicit TokenSecret(std::string bytes);
  // The file's content without trailing whitespace; throws Error(kInvalidArgument) when it
  // cannot be read or is too short.
  static TokenSecret from_file(const std::string& path);
  // 32 random bytes as 64 hex digits, fit for a secret file.
  static std::string generate();

  const std::string& bytes() const { return bytes_; }

 private:
  std::string bytes_;
};

// Claims for a new token: issued now, valid for ttl, with a fresh random id. Throws
// Error(kInvalidArgument) for a bad scene id (other than "*") or a ttl that is not positive.
TokenClaims make_claims(std::string scene, Role role, std::chrono::seconds ttl, Clock::time_point now = Clock::now());

std::string mint_token(const TokenSecret& secret, const TokenClaims& claims);

// Either claims or an error.
struct TokenCheck {
  std::optional<TokenClaims> claims;
  TokenError error = TokenError::kMalformed;
  bool ok() const { return claims.has_value(); }
};

struct TokenVerifyOptions {
  // Tolerated clock difference between the minting and the verifying machine (issued_at only;
  // expiry is exact).
  std::chrono::seconds clock_skew{60};
};

// Format, signature and validity period.
TokenCheck verify_token(const TokenSecret& secret, std::string_view token, Clock::time_point now = Clock::now(),
                        const TokenVerifyOptions& options = {});

// Scene and role of verified claims; `scene` nullopt skips the scene check (calls that name no
// scene). An empty scene never matches.
std::optional<TokenError> authorize(const TokenClaims& claims, std::optional<std::string_view> scene,
                                    std::initializer_list<Role> roles);

// verify_token, then authorize.
TokenCheck verify_token_for(const TokenSecret& secret, std::string_view token, std::optional<std::string_view> scene,
                            std::initializer_list<Role> roles, Clock::time_point now = Clock::now(),
                            const TokenVerifyOptions& options = {});

// The token of an incoming call (metadata "authorization: Bearer <token>", scheme
// case-insensitive); empty when there is none.
std::string bearer_token(const grpc::ServerContextBase& context);

}  // namespace slamcast::rpc
