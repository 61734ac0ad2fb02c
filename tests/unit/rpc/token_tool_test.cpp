// The slamcast-token binary.

#include <gtest/gtest.h>

#include <sys/stat.h>

#include "slamcast/rpc/auth.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

std::string trim(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r')) s.pop_back();
  return s;
}

TEST(TokenTool, NewSecretMintInspect) {
  test::TempDir dir;
  const std::string secret_file = dir.path() + "/secret";
  const auto created = test::run_command({SLAMCAST_TOKEN_TOOL, "--new-secret", secret_file});
  ASSERT_EQ(created.exit_code, 0) << created.out;
  struct stat info {};
  ASSERT_EQ(stat(secret_file.c_str(), &info), 0);
  EXPECT_EQ(info.st_mode & 0777, 0600u);
  EXPECT_NE(test::run_command({SLAMCAST_TOKEN_TOOL, "--new-secret", secret_file}).exit_code, 0)
      << "an existing secret was overwritten";

  const auto minted =
      test::run_command({SLAMCAST_TOKEN_TOOL, "--secret-file", secret_file, "--scene", "lab", "--role", "capture",
                         "--ttl", "2h"});
  ASSERT_EQ(minted.exit_code, 0) << minted.out;
  const std::string token = trim(minted.out);
  const TokenSecret secret = TokenSecret::from_file(secret_file);
  const TokenCheck check = verify_token_for(secret, token, "lab", {Role::kCapture});
  ASSERT_TRUE(check.ok()) << to_string(check.error);
  EXPECT_EQ(check.claims->expires_at - check.claims->issued_at, std::chrono::hours(2));

  const auto inspected = test::run_command({SLAMCAST_TOKEN_TOOL, "--secret-file", secret_file, "--inspect", token});
  EXPECT_EQ(inspected.exit_code, 0);
  EXPECT_NE(inspected.out.find("scene lab"), std::string::npos) << inspected.out;
  EXPECT_NE(inspected.out.find("role capture"), std::string::npos) << inspected.out;

  const auto forged = test::run_command(
      {SLAMCAST_TOKEN_TOOL, "--secret-file", secret_file, "--inspect", token.substr(0, token.size() - 2) + "AA"});
  EXPECT_EQ(forged.exit_code, 1);
  EXPECT_NE(forged.out.find("invalid"), std::string::npos) << forged.out;
}

TEST(TokenTool, SecretFileFromTheEnvironment) {
  test::TempDir dir;
  const std::string secret_file = dir.write("secret", TokenSecret::generate());
  const auto minted = test::run_command({SLAMCAST_TOKEN_TOOL, "--scene", "*", "--role", "admin"},
                                        {"SLAMCAST_TOKEN_SECRET_FILE=" + secret_file});
  ASSERT_EQ(minted.exit_code, 0) << minted.out;
  EXPECT_TRUE(verify_token_for(TokenSecret::from_file(secret_file), trim(minted.out), "x", {Role::kAdmin}).ok());
}

TEST(TokenTool, Errors) {
  test::TempDir dir;
  const std::string secret_file = dir.write("secret", TokenSecret::generate());
  const std::string short_secret = dir.write("short", "tiny");
  for (const std::vector<std::string>& args : std::vector<std::vector<std::string>>{
           {"--secret-file", secret_file, "--scene", "lab", "--role", "root"},
           {"--secret-file", secret_file, "--scene", "bad scene"},
           {"--secret-file", secret_file},
           {"--scene", "lab"},
           {"--secret-file", short_secret, "--scene", "lab"},
           {"--secret-file", secret_file, "--scene", "lab", "--ttl", "0"},
           {"--secret-file", secret_file, "--scene", "lab", "--ttl", "forever"},
           {"--new-secret", dir.path() + "/n", "--scene", "lab"}}) {
    std::vector<std::string> argv{SLAMCAST_TOKEN_TOOL};
    argv.insert(argv.end(), args.begin(), args.end());
    const auto result = test::run_command(argv);
    EXPECT_NE(result.exit_code, 0) << args.back();
    EXPECT_EQ(result.out.find("sc1."), std::string::npos) << "printed a token for " << args.back();
  }
  const auto help = test::run_command({SLAMCAST_TOKEN_TOOL, "--help"});
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("SLAMCAST_TOKEN_SECRET_FILE"), std::string::npos) << help.out;
}

}  // namespace
}  // namespace slamcast::rpc
