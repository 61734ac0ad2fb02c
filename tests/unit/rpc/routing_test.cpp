#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>

#include "slamcast/core/error.h"
#include "slamcast/rpc/routing.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

using namespace std::chrono_literals;

std::vector<std::string> scenes(int n) {
  std::vector<std::string> out;
  for (int i = 0; i < n; ++i) out.push_back("scene-" + std::to_string(i));
  return out;
}

TEST(Routing, ParseSpecs) {
  const BackendSpec list = parse_backend_spec(" b:50052, a:50052 ,a:50052,[::1]:7");
  EXPECT_FALSE(list.uses_dns());
  EXPECT_EQ(list.addresses, (std::vector<std::string>{"[::1]:7", "a:50052", "b:50052"}));
  const BackendSpec dns = parse_backend_spec("dns:///model-server-headless:50052");
  EXPECT_TRUE(dns.uses_dns());
  EXPECT_EQ(dns.dns_host, "model-server-headless");
  EXPECT_EQ(dns.dns_port, 50052);
  const BackendSpec file = parse_backend_spec("file: /etc/slamcast/model-servers ");
  EXPECT_TRUE(file.uses_file());
  EXPECT_TRUE(file.refreshable());
  EXPECT_FALSE(list.refreshable());
  EXPECT_EQ(file.file, "/etc/slamcast/model-servers");
  for (const char* bad : {"", " , ", "a", "a:0", "dns:///name", "dns:///name:0", "a:1,b", "file:", "file:  "}) {
    EXPECT_THROW(parse_backend_spec(bad), Error) << bad;
  }
}

TEST(Routing, StableHashIsFixed) {
  // Routing must agree across processes, machines and builds: pin the function.
  // (Values computed independently from the definition: FNV-1a 64, then splitmix64.)
  EXPECT_EQ(stable_hash("lab"), 0x2a74a64e40c603daull);
  EXPECT_EQ(stable_hash(""), 0xc3817c016ba4ff30ull);
  EXPECT_EQ(stable_hash("m1:50052#0"), 0x1568d914da866d90ull);
}

TEST(Routing, OwnerIsIndependentOfListOrder) {
  const HashRing a({"m1:50052", "m2:50052", "m3:50052"});
  const HashRing b({"m3:50052", "m1:50052", "m2:50052", "m1:50052"});
  EXPECT_EQ(b.backends().size(), 3u);
  for (const auto& scene : scenes(500)) EXPECT_EQ(a.owner(scene), b.owner(scene)) << scene;
}

TEST(Routing, SpreadsScenesOverReplicas) {
  const HashRing ring({"m1:50052", "m2:50052", "m3:50052", "m4:50052"});
  std::map<std::string, int> load;
  constexpr int kScenes = 4000;
  for (const auto& scene : scenes(kScenes)) ++load[ring.owner(scene)];
  ASSERT_EQ(load.size(), 4u);
  for (const auto& [backend, n] : load) {
    EXPECT_GT(n, kScenes / 4 * 0.75) << backend;
    EXPECT_LT(n, kScenes / 4 * 1.25) << backend;
  }
}

TEST(Routing, AddingAReplicaMovesOnlyItsShare) {
  const HashRing before({"m1:50052", "m2:50052", "m3:50052"});
  const HashRing after({"m1:50052", "m2:50052", "m3:50052", "m4:50052"});
  int moved = 0;
  constexpr int kScenes = 4000;
  for (const auto& scene : scenes(kScenes)) {
    if (before.owner(scene) != after.owner(scene)) {
      ++moved;
      EXPECT_EQ(after.owner(scene), "m4:50052") << "a scene moved between old replicas";
    }
  }
  EXPECT_GT(moved, kScenes / 4 * 0.7);
  EXPECT_LT(moved, kScenes / 4 * 1.3);
}

TEST(Routing, EmptyRingIsUnavailable) {
  const HashRing ring({});
  EXPECT_TRUE(ring.empty());
  try {
    ring.owner("lab");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnavailable);
  }
}

TEST(Routing, ResolvesDnsNames) {
  const auto addresses = resolve_backends(parse_backend_spec("dns:///localhost:50052"));
  ASSERT_FALSE(addresses.empty());
  EXPECT_TRUE(std::set<std::string>(addresses.begin(), addresses.end()).count("127.0.0.1:50052")) << addresses[0];
  try {
    resolve_backends(parse_backend_spec("dns:///no-such-host.invalid:1"));
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnavailable);
  }
  EXPECT_EQ(resolve_backends(parse_backend_spec("a:1,b:2")), (std::vector<std::string>{"a:1", "b:2"}));
}

TEST(Routing, DirectoryKeepsItsRingAndRefreshes) {
  BackendDirectory fixed(parse_backend_spec("m1:1,m2:1"), 10ms);
  EXPECT_EQ(fixed.ring()->backends().size(), 2u);
  EXPECT_FALSE(fixed.refresh());
  const std::string owner = fixed.owner("lab");
  EXPECT_TRUE(owner == "m1:1" || owner == "m2:1");

  BackendDirectory dns(parse_backend_spec("dns:///localhost:9"), 20ms);
  EXPECT_FALSE(dns.ring()->empty());
  std::this_thread::sleep_for(100ms);  // the resolver thread runs a few rounds without changes
  EXPECT_FALSE(dns.refresh());
  EXPECT_THROW(BackendDirectory(parse_backend_spec("dns:///no-such-host.invalid:1"), 1s), Error);
}

// Replaces a file the way a mounted ConfigMap changes: a new file renamed over the old one.
void replace_file(const std::string& path, const std::string& content) {
  {
    std::ofstream out(path + ".new");
    out << content;
  }
  std::filesystem::rename(path + ".new", path);
}

TEST(Routing, BackendsFileIsReadAndFollowed) {
  const test::TempDir dir;
  const std::string path = dir.write("replicas", "# model servers\n m2:50052, m1:50052\n\tm1:50052 # again\n\n");
  const BackendSpec spec = parse_backend_spec("file:" + path);
  EXPECT_EQ(resolve_backends(spec), (std::vector<std::string>{"m1:50052", "m2:50052"}));

  auto code_of = [](const BackendSpec& s) -> std::optional<ErrorCode> {
    try {
      resolve_backends(s);
    } catch (const Error& e) {
      return e.code();
    }
    return std::nullopt;
  };
  EXPECT_EQ(code_of(parse_backend_spec("file:" + dir.path() + "/missing")), ErrorCode::kUnavailable);
  EXPECT_EQ(code_of(parse_backend_spec("file:" + dir.write("empty", "# nothing yet\n"))), ErrorCode::kUnavailable);
  EXPECT_EQ(code_of(parse_backend_spec("file:" + dir.write("bad", "m1:50052 m2\n"))), ErrorCode::kInvalidArgument);
  EXPECT_THROW(BackendDirectory(parse_backend_spec("file:" + dir.path() + "/missing"), 1s), Error);

  // The resolver thread follows the file; a file that breaks keeps the last ring.
  BackendDirectory directory(spec, 20ms);
  std::atomic<int> changes{0};
  directory.on_change([&](const HashRing& ring) {
    if (ring.backends() == std::vector<std::string>{"m1:50052", "m2:50052", "m3:50052"}) ++changes;
  });
  replace_file(path, "m3:50052\nm2:50052\nm1:50052\n");
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  while (changes.load() == 0 && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(5ms);
  EXPECT_EQ(changes.load(), 1);
  EXPECT_EQ(directory.ring()->backends().size(), 3u);
  replace_file(path, "broken\n");
  EXPECT_FALSE(directory.refresh());
  std::filesystem::remove(path);
  EXPECT_FALSE(directory.refresh());
  EXPECT_EQ(directory.ring()->backends().size(), 3u);
  replace_file(path, "m1:50052");
  EXPECT_TRUE(directory.refresh() || directory.ring()->backends().size() == 1u);  // or the thread was first
  EXPECT_EQ(directory.ring()->backends(), std::vector<std::string>{"m1:50052"});
}

TEST(Routing, ChannelPool) {
  ChannelPool pool(ChannelOptions{});
  auto a = pool.get("127.0.0.1:1");
  EXPECT_EQ(pool.get("127.0.0.1:1"), a);
  pool.get("127.0.0.1:2");
  EXPECT_EQ(pool.size(), 2u);
  pool.retain({"127.0.0.1:2"});
  EXPECT_EQ(pool.size(), 1u);
  EXPECT_NE(pool.get("127.0.0.1:1"), a);

  // TLS files are checked when the pool is made, not when its first channel is.
  ChannelOptions tls;
  tls.tls = true;
  tls.tls_ca_file = "/no/such/ca.pem";
  EXPECT_THROW(ChannelPool{tls}, Error);
}

}  // namespace
}  // namespace slamcast::rpc
