#include "slamcast/rpc/auth.h"

#include <array>
#include <cctype>
#include <charconv>
#include <cstdint>
#include <fstream>
#include <iterator>
#include <vector>

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>

#include "slamcast/rpc/scene_id.h"

namespace slamcast::rpc {
namespace {

constexpr std::string_view kPrefix = "sc1";
constexpr size_t kMaxTokenLength = 1024;
constexpr size_t kSignatureBytes = 32;
constexpr size_t kTokenIdBytes = 12;
constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_";

std::string base64url_encode(std::string_view bytes) {
  std::string out;
  out.reserve((bytes.size() * 4 + 2) / 3);
  uint32_t acc = 0;
  int bits = 0;
  for (unsigned char c : bytes) {
    acc = (acc << 8) | c;
    bits += 8;
    while (bits >= 6) {
      bits -= 6;
      out += kAlphabet[(acc >> bits) & 63];
    }
  }
  if (bits > 0) out += kAlphabet[(acc << (6 - bits)) & 63];
  return out;
}

int base64url_value(char c) {
  if (c >= 'A' && c <= 'Z') return c - 'A';
  if (c >= 'a' && c <= 'z') return c - 'a' + 26;
  if (c >= '0' && c <= '9') return c - '0' + 52;
  if (c == '-') return 62;
  if (c == '_') return 63;
  return -1;
}

// Strict: no padding, no foreign characters, and unused trailing bits must be zero, so every
// byte string has exactly one encoding.
std::optional<std::string> base64url_decode(std::string_view text) {
  if (text.size() % 4 == 1) return std::nullopt;
  std::string out;
  out.reserve(text.size() * 3 / 4);
  uint32_t acc = 0;
  int bits = 0;
  for (char c : text) {
    const int v = base64url_value(c);
    if (v < 0) return std::nullopt;
    acc = (acc << 6) | static_cast<uint32_t>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out += static_cast<char>((acc >> bits) & 0xFF);
    }
  }
  if (bits > 0 && (acc & ((1u << bits) - 1)) != 0) return std::nullopt;
  return out;
}

std::string hex(const unsigned char* bytes, size_t n) {
  static constexpr char digits[] = "0123456789abcdef";
  std::string out;
  for (size_t i = 0; i < n; ++i) {
    out += digits[bytes[i] >> 4];
    out += digits[bytes[i] & 15];
  }
  return out;
}

std::string random_hex(size_t bytes) {
  std::vector<unsigned char> buffer(bytes);
  if (RAND_bytes(buffer.data(), static_cast<int>(buffer.size())) != 1) {
    throw Error(ErrorCode::kInternal, "OpenSSL RAND_bytes failed");
  }
  return hex(buffer.data(), buffer.size());
}

std::array<unsigned char, kSignatureBytes> sign(const TokenSecret& secret, std::string_view message) {
  std::array<unsigned char, kSignatureBytes> mac{};
  unsigned int length = 0;
  const auto* result = HMAC(EVP_sha256(), secret.bytes().data(), static_cast<int>(secret.bytes().size()),
                            reinterpret_cast<const unsigned char*>(message.data()), message.size(), mac.data(), &length);
  if (result == nullptr || length != kSignatureBytes) throw Error(ErrorCode::kInternal, "OpenSSL HMAC failed");
  return mac;
}

std::optional<int64_t> parse_seconds(std::string_view text) {
  int64_t value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || ec != std::errc() || end != text.data() + text.size() || value < 0) return std::nullopt;
  return value;
}

bool is_hex_id(std::string_view id) {
  if (id.size() != 2 * kTokenIdBytes) return false;
  for (char c : id) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

bool valid_token_scene(std::string_view scene) { return scene == "*" || is_valid_scene_id(scene); }

int64_t unix_seconds(Clock::time_point t) {
  return std::chrono::duration_cast<std::chrono::seconds>(t.time_since_epoch()).count();
}

Clock::time_point from_unix_seconds(int64_t s) { return Clock::time_point(std::chrono::seconds(s)); }

// Splits the payload "<scene>|<role>|<iat>|<exp>|<id>".
std::optional<TokenClaims> parse_payload(std::string_view payload) {
  std::array<std::string_view, 5> fields;
  size_t start = 0;
  for (size_t i = 0; i < fields.size(); ++i) {
    const size_t bar = payload.find('|', start);
    const bool last = i + 1 == fields.size();
    if (last != (bar == std::string_view::npos)) return std::nullopt;
    fields[i] = payload.substr(start, last ? std::string_view::npos : bar - start);
    start = bar + 1;
  }
  const auto role = parse_role(fields[1]);
  const auto issued = parse_seconds(fields[2]);
  const auto expires = parse_seconds(fields[3]);
  if (!valid_token_scene(fields[0]) || !role || !issued || !expires || !is_hex_id(fields[4])) return std::nullopt;
  TokenClaims claims;
  claims.scene = std::string(fields[0]);
  claims.role = *role;
  claims.issued_at = from_unix_seconds(*issued);
  claims.expires_at = from_unix_seconds(*expires);
  claims.token_id = std::string(fields[4]);
  return claims;
}

TokenCheck failure(TokenError error) { return TokenCheck{std::nullopt, error}; }

}  // namespace

std::string_view to_string(Role role) {
  switch (role) {
    case Role::kCapture: return "capture";
    case Role::kExplore: return "explore";
    case Role::kIngest: return "ingest";
    case Role::kAdmin: return "admin";
  }
  return "unknown";
}

std::optional<Role> parse_role(std::string_view name) {
  for (Role role : {Role::kCapture, Role::kExplore, Role::kIngest, Role::kAdmin}) {
    if (name == to_string(role)) return role;
  }
  return std::nullopt;
}

std::string_view to_string(TokenError error) {
  switch (error) {
    case TokenError::kMissing: return "no bearer token";
    case TokenError::kMalformed: return "malformed token";
    case TokenError::kBadSignature: return "token signature does not match";
    case TokenError::kExpired: return "token expired";
    case TokenError::kNotYetValid: return "token issued in the future";
    case TokenError::kWrongScene: return "token is for another scene";
    case TokenError::kWrongRole: return "token is for another role";
  }
  return "token rejected";
}

grpc::StatusCode to_grpc_code(TokenError error) {
  switch (error) {
    case TokenError::kWrongScene:
    case TokenError::kWrongRole: return grpc::StatusCode::PERMISSION_DENIED;
    default: return grpc::StatusCode::UNAUTHENTICATED;
  }
}

grpc::Status to_status(TokenError error) { return grpc::Status(to_grpc_code(error), std::string(to_string(error))); }

TokenSecret::TokenSecret(std::string bytes) : bytes_(std::move(bytes)) {
  if (bytes_.size() < kMinBytes) {
    throw Error(ErrorCode::kInvalidArgument,
                "token secret must have at least " + std::to_string(kMinBytes) + " bytes (got " +
                    std::to_string(bytes_.size()) + ")");
  }
}

TokenSecret TokenSecret::from_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::kInvalidArgument, "cannot read token secret file '" + path + "'");
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  while (!bytes.empty() && std::isspace(static_cast<unsigned char>(bytes.back()))) bytes.pop_back();
  try {
    return TokenSecret(std::move(bytes));
  } catch (const Error& e) {
    throw Error(ErrorCode::kInvalidArgument, "'" + path + "': " + e.what());
  }
}

std::string TokenSecret::generate() { return random_hex(32); }

TokenClaims make_claims(std::string scene, Role role, std::chrono::seconds ttl, Clock::time_point now) {
  if (scene != "*") require_valid_scene_id(scene);
  if (ttl.count() <= 0) throw Error(ErrorCode::kInvalidArgument, "token lifetime must be positive");
  TokenClaims claims;
  claims.scene = std::move(scene);
  claims.role = role;
  claims.issued_at = from_unix_seconds(unix_seconds(now));
  claims.expires_at = claims.issued_at + ttl;
  claims.token_id = random_hex(kTokenIdBytes);
  return claims;
}

std::string mint_token(const TokenSecret& secret, const TokenClaims& claims) {
  if (!valid_token_scene(claims.scene)) require_valid_scene_id(claims.scene);
  if (!is_hex_id(claims.token_id)) throw Error(ErrorCode::kInvalidArgument, "token id must be 24 hex digits");
  const int64_t issued = unix_seconds(claims.issued_at);
  const int64_t expires = unix_seconds(claims.expires_at);
  if (issued < 0 || expires <= issued) throw Error(ErrorCode::kInvalidArgument, "token must expire after it is issued");
  const std::string payload = claims.scene + "|" + std::string(to_string(claims.role)) + "|" + std::to_string(issued) +
                              "|" + std::to_string(expires) + "|" + claims.token_id;
  std::string signed_part = std::string(kPrefix) + "." + base64url_encode(payload);
  const auto mac = sign(secret, signed_part);
  return signed_part + "." + base64url_encode(std::string_view(reinterpret_cast<const char*>(mac.data()), mac.size()));
}

TokenCheck verify_token(const TokenSecret& secret, std::string_view token, Clock::time_point now,
                        const TokenVerifyOptions& options) {
  if (token.empty()) return failure(TokenError::kMissing);
  if (token.size() > kMaxTokenLength) return failure(TokenError::kMalformed);
  const size_t first_dot = token.find('.');
  const size_t last_dot = token.rfind('.');
  if (first_dot == std::string_view::npos || first_dot == last_dot || token.substr(0, first_dot) != kPrefix) {
    return failure(TokenError::kMalformed);
  }
  const std::string_view signed_part = token.substr(0, last_dot);
  const std::string_view payload_text = token.substr(first_dot + 1, last_dot - first_dot - 1);
  const auto signature = base64url_decode(token.substr(last_dot + 1));
  if (!signature || signature->size() != kSignatureBytes || payload_text.empty() ||
      payload_text.find('.') != std::string_view::npos) {
    return failure(TokenError::kMalformed);
  }
  const auto expected = sign(secret, signed_part);
  if (CRYPTO_memcmp(expected.data(), signature->data(), kSignatureBytes) != 0) {
    return failure(TokenError::kBadSignature);
  }
  const auto payload = base64url_decode(payload_text);
  if (!payload) return failure(TokenError::kMalformed);
  auto claims = parse_payload(*payload);
  if (!claims) return failure(TokenError::kMalformed);
  if (now >= claims->expires_at) return failure(TokenError::kExpired);
  if (claims->issued_at > now + options.clock_skew) return failure(TokenError::kNotYetValid);
  return TokenCheck{std::move(claims), TokenError::kMalformed};
}

std::optional<TokenError> authorize(const TokenClaims& claims, std::optional<std::string_view> scene,
                                    std::initializer_list<Role> roles) {
  if (scene && (scene->empty() || (claims.scene != "*" && claims.scene != *scene))) return TokenError::kWrongScene;
  for (Role role : roles) {
    if (claims.role == role) return std::nullopt;
  }
  return TokenError::kWrongRole;
}

TokenCheck verify_token_for(const TokenSecret& secret, std::string_view token, std::optional<std::string_view> scene,
                            std::initializer_list<Role> roles, Clock::time_point now,
                            const TokenVerifyOptions& options) {
  TokenCheck check = verify_token(secret, token, now, options);
  if (!check.ok()) return check;
  if (const auto error = authorize(*check.claims, scene, roles)) return failure(*error);
  return check;
}

std::string bearer_token(const grpc::ServerContextBase& context) {
  const auto& metadata = context.client_metadata();
  const auto it = metadata.find("authorization");
  if (it == metadata.end()) return {};
  const std::string_view value(it->second.data(), it->second.size());
  constexpr std::string_view scheme = "bearer ";
  if (value.size() <= scheme.size()) return {};
  for (size_t i = 0; i < scheme.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(value[i])) != scheme[i]) return {};
  }
  std::string_view token = value.substr(scheme.size());
  while (!token.empty() && token.front() == ' ') token.remove_prefix(1);
  return std::string(token);
}

}  // namespace slamcast::rpc
