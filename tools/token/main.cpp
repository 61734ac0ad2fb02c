// slamcast-token: mints the bearer tokens the gateway checks, creates token secrets, and
// inspects tokens.
//
//   slamcast-token --new-secret secret.txt
//   slamcast-token --secret-file secret.txt --scene lab --role explore --ttl 12h
//   slamcast-token --secret-file secret.txt --inspect <token>

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>
#include <iostream>
#include <string>

#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/rpc/cli.h"

namespace {

using slamcast::Error;
using slamcast::ErrorCode;
namespace rpc = slamcast::rpc;

void write_new_secret(const std::string& path) {
  const int fd = open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL, 0600);
  if (fd < 0) {
    throw Error(ErrorCode::kInvalidArgument, "cannot create '" + path + "': " + std::strerror(errno) +
                                                 (errno == EEXIST ? " (an existing secret is never overwritten)" : ""));
  }
  const std::string content = rpc::TokenSecret::generate() + "\n";
  const bool written = write(fd, content.data(), content.size()) == static_cast<ssize_t>(content.size());
  const bool closed = close(fd) == 0;
  if (!written || !closed) throw Error(ErrorCode::kInternal, "cannot write '" + path + "'");
}

std::string utc(rpc::Clock::time_point t) {
  const std::time_t seconds = rpc::Clock::to_time_t(t);
  std::tm tm{};
  gmtime_r(&seconds, &tm);
  char text[32];
  std::strftime(text, sizeof text, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return text;
}

}  // namespace

int main(int argc, char** argv) {
  rpc::CommandLine cli("slamcast-token", "Mints, creates secrets for and inspects slamcast bearer tokens.");
  std::string secret_file, scene, role = "explore", new_secret, inspect;
  std::chrono::milliseconds ttl = std::chrono::hours(24);
  std::string log_level = "warn";
  CLI::App& app = cli.app();
  auto* secret_opt = app.add_option("--secret-file", secret_file, "File with the shared HMAC secret (>= 32 bytes)")
                         ->envname("SLAMCAST_TOKEN_SECRET_FILE");
  auto* scene_opt = app.add_option("--scene", scene, "Scene id the token grants, or '*' for every scene");
  app.add_option("--role", role, "capture, explore, ingest or admin")
      ->check(CLI::IsMember({"capture", "explore", "ingest", "admin"}))
      ->capture_default_str();
  cli.add_duration_option("--ttl", ttl, "Lifetime of the token");
  auto* new_secret_opt = app.add_option("--new-secret", new_secret, "Write a new random secret to this file and exit");
  auto* inspect_opt = app.add_option("--inspect", inspect, "Verify a token with --secret-file and print its claims");
  new_secret_opt->excludes(secret_opt)->excludes(scene_opt)->excludes(inspect_opt);
  inspect_opt->excludes(scene_opt);
  cli.add_log_level_flag(log_level);
  if (auto exit_code = cli.parse(argc, argv)) return *exit_code;

  return rpc::run_main([&] {
    if (!new_secret.empty()) {
      write_new_secret(new_secret);
      return 0;
    }
    if (secret_file.empty()) throw Error(ErrorCode::kInvalidArgument, "--secret-file is required");
    const rpc::TokenSecret secret = rpc::TokenSecret::from_file(secret_file);
    if (!inspect.empty()) {
      const rpc::TokenCheck check = rpc::verify_token(secret, inspect);
      if (!check.ok()) {
        std::cout << "invalid: " << rpc::to_string(check.error) << std::endl;
        return 1;
      }
      const rpc::TokenClaims& claims = *check.claims;
      std::cout << "scene " << claims.scene << "\nrole " << rpc::to_string(claims.role) << "\nissued "
                << utc(claims.issued_at) << "\nexpires " << utc(claims.expires_at) << "\nid " << claims.token_id
                << std::endl;
      return 0;
    }
    if (scene.empty()) throw Error(ErrorCode::kInvalidArgument, "--scene is required");
    const auto ttl_seconds = std::chrono::duration_cast<std::chrono::seconds>(ttl);
    const rpc::TokenClaims claims = rpc::make_claims(scene, *rpc::parse_role(role), ttl_seconds);
    std::cout << rpc::mint_token(secret, claims) << std::endl;
    return 0;
  });
}
