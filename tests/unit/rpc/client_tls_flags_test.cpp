#include <gtest/gtest.h>

#include <cstdlib>
#include <string>
#include <vector>

#include "slamcast/core/error.h"
#include "slamcast/rpc/cli.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

// The message of the Error(kInvalidArgument) `body` throws; "" when it throws nothing.
template <typename Body>
std::string invalid_argument(Body body) {
  try {
    body();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << e.what();
    return e.what();
  }
  return "";
}

std::optional<int> parse(CommandLine& cli, std::vector<std::string> args) {
  std::vector<const char*> argv{"prog"};
  for (const auto& a : args) argv.push_back(a.c_str());
  return cli.parse(static_cast<int>(argv.size()), argv.data());
}

// Default flags with `set` applied.
template <typename Set>
ClientTlsFlags with(Set set) {
  ClientTlsFlags tls;
  set(tls);
  return tls;
}

TEST(ClientTlsFlags, FiveFlagsUnderThePrefixEachWithItsVariable) {
  CommandLine cli("prog", "test");
  ClientTlsFlags uplink;
  ClientTlsFlags peers;
  uplink.add_to(cli.app(), "--model-server", "model servers");
  peers.add_to(cli.app(), "--peer", "other model servers");
  setenv("SLAMCAST_PEER_TLS_SERVER_NAME", "ring.example", 1);
  setenv("SLAMCAST_PEER_TLS_CA", "/env/ca.pem", 1);
  const auto exit_code = parse(cli, {"--model-server-tls", "--model-server-tls-ca", "ca.pem",
                                     "--model-server-tls-server-name", "ms.example", "--model-server-tls-cert",
                                     "c.pem", "--model-server-tls-key", "k.pem", "--peer-tls-ca", "/flag/ca.pem"});
  unsetenv("SLAMCAST_PEER_TLS_SERVER_NAME");
  unsetenv("SLAMCAST_PEER_TLS_CA");
  ASSERT_FALSE(exit_code.has_value());
  EXPECT_TRUE(uplink.enabled);
  EXPECT_EQ(uplink.ca_file, "ca.pem");
  EXPECT_EQ(uplink.server_name, "ms.example");
  EXPECT_EQ(uplink.cert_file, "c.pem");
  EXPECT_EQ(uplink.key_file, "k.pem");
  EXPECT_FALSE(peers.enabled);
  EXPECT_EQ(peers.ca_file, "/flag/ca.pem");  // the command line wins
  EXPECT_EQ(peers.server_name, "ring.example");
  EXPECT_TRUE(peers.used());  // implied by the CA
  EXPECT_TRUE(peers.cert_file.empty() && peers.key_file.empty());

  const std::string help = cli.app().help();
  for (const char* expected : {"SLAMCAST_MODEL_SERVER_TLS_KEY", "Connect to the other model servers with TLS",
                               "implies --peer-tls", "PEM private key of --model-server-tls-cert"}) {
    EXPECT_NE(help.find(expected), std::string::npos) << expected;
  }
}

TEST(ClientTlsFlags, UsedWhenAskedForOrImpliedByAFile) {
  ClientTlsFlags tls;
  EXPECT_FALSE(tls.used());
  tls.server_name = "x";
  EXPECT_FALSE(tls.used());
  tls.key_file = "k.pem";
  EXPECT_FALSE(tls.used());
  EXPECT_TRUE(with([](ClientTlsFlags& t) { t.enabled = true; }).used());
  EXPECT_TRUE(with([](ClientTlsFlags& t) { t.ca_file = "ca.pem"; }).used());
  EXPECT_TRUE(with([](ClientTlsFlags& t) { t.cert_file = "c.pem"; }).used());
}

TEST(ClientTlsFlags, ValidateNamesTheFlags) {
  const auto error_of = [](const ClientTlsFlags& tls, const std::string& prefix) {
    return invalid_argument([&] { tls.validate(prefix); });
  };
  EXPECT_EQ(error_of(with([](ClientTlsFlags& t) { t.cert_file = "c.pem"; }), "--peer"),
            "--peer-tls-cert and --peer-tls-key go together (the client certificate and its key)");
  EXPECT_EQ(error_of(with([](ClientTlsFlags& t) { t.key_file = "k.pem"; }), "--model-server"),
            "--model-server-tls-cert and --model-server-tls-key go together (the client certificate and its key)");
  EXPECT_EQ(error_of(with([](ClientTlsFlags& t) { t.server_name = "ms"; }), "--reconstruction"),
            "--reconstruction-tls-server-name needs --reconstruction-tls, --reconstruction-tls-ca or "
            "--reconstruction-tls-cert");
  EXPECT_EQ(error_of(with([](ClientTlsFlags& t) { t.enabled = true, t.server_name = "ms"; }), "--peer"), "");
  EXPECT_EQ(error_of(ClientTlsFlags{}, "--peer"), "");
}

TEST(ClientTlsFlags, ApplyToSetsTheChannelAndChecksTheFiles) {
  const test::TempDir dir;
  const test::CertificateAuthority ca;
  const auto client = ca.issue("client");
  const std::string ca_file = dir.write("ca.pem", ca.cert_pem());
  const std::string cert_file = dir.write("client.crt", client.cert_pem);
  const std::string key_file = dir.write("client.key", client.key_pem);

  ChannelOptions plain;
  ClientTlsFlags{}.apply_to(plain, "--peer");
  EXPECT_FALSE(plain.tls);

  ChannelOptions options;
  options.target = "kept:1";
  ClientTlsFlags tls;
  tls.ca_file = ca_file;
  tls.server_name = "localhost";
  tls.cert_file = cert_file;
  tls.key_file = key_file;
  tls.apply_to(options, "--peer");
  EXPECT_TRUE(options.tls);
  EXPECT_EQ(options.tls_ca_file, ca_file);
  EXPECT_EQ(options.tls_server_name, "localhost");
  EXPECT_EQ(options.tls_cert_file, cert_file);
  EXPECT_EQ(options.tls_key_file, key_file);
  EXPECT_EQ(options.target, "kept:1");

  const auto error_of = [](const ClientTlsFlags& tls, const std::string& prefix) {
    ChannelOptions unused;
    return invalid_argument([&] { tls.apply_to(unused, prefix); });
  };
  EXPECT_EQ(error_of(with([](ClientTlsFlags& t) { t.server_name = "x"; }), "--peer"),
            "--peer-tls-server-name needs --peer-tls, --peer-tls-ca or --peer-tls-cert");
  const std::string missing = dir.path() + "/missing";
  EXPECT_EQ(error_of(with([&](ClientTlsFlags& t) { t.ca_file = missing; }), "--peer"),
            "--peer-tls-ca: cannot read '" + missing + "'");
  const std::string other_key = dir.write("other.key", ca.issue("other").key_pem);
  const std::string wrong_key =
      error_of(with([&](ClientTlsFlags& t) { t.cert_file = cert_file, t.key_file = other_key; }), "--model-server");
  EXPECT_EQ(wrong_key.rfind("--model-server-tls-key: '" + other_key + "'", 0), 0u) << wrong_key;
  const std::string key_as_ca = error_of(with([&](ClientTlsFlags& t) { t.ca_file = key_file; }), "--reconstruction");
  EXPECT_EQ(key_as_ca.rfind("--reconstruction-tls-ca: '" + key_file + "'", 0), 0u) << key_as_ca;
}

}  // namespace
}  // namespace slamcast::rpc
