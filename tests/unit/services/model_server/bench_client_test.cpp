// The benchmark client against a real server: what it counts is what the server sent.

#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include "slamcast/explore_bench/bench_client.h"
#include "support.h"

namespace slamcast::test {
namespace {

// Sockets of this process connected to the server's port (client ends of connections).
size_t connections_to(int port) {
  size_t n = 0;
  for (int fd = 0; fd < 4096; ++fd) {
    // gRPC's sockets are dual-stack IPv6 ones with v4-mapped addresses.
    sockaddr_storage peer{};
    socklen_t length = sizeof(peer);
    if (getpeername(fd, reinterpret_cast<sockaddr*>(&peer), &length) != 0) continue;
    if (peer.ss_family == AF_INET) n += ntohs(reinterpret_cast<sockaddr_in*>(&peer)->sin_port) == port ? 1 : 0;
    if (peer.ss_family == AF_INET6) n += ntohs(reinterpret_cast<sockaddr_in6*>(&peer)->sin6_port) == port ? 1 : 0;
  }
  return n;
}

TEST(BenchClientTest, CountsEveryBlockOfAJoinAndOfTheUpdatesAfterIt) {
  model_server::ModelServer server(test_config());
  server.start();
  auto channel = channel_to(server.port());
  const TsdfMap model = make_model(51);
  auto source = ingest(channel, "bench", record_batches(model, 200));
  const size_t blocks = convert_model(model).size();

  explore_bench::BenchOptions options;
  options.channel.target = "127.0.0.1:" + std::to_string(server.port());
  options.scene = "bench";
  options.viewers = 4;
  options.rate_hz = 200;
  options.max_blocks = 64;
  options.until_synced = true;
  options.duration = std::chrono::seconds(20);
  explore_bench::BenchViewers viewers(options);
  EXPECT_EQ(viewers.connected(), 4u);
  EXPECT_GE(connections_to(server.port()), 4u + 1);  // one of their own each, plus the ingest's

  const auto join = viewers.run(options);
  EXPECT_TRUE(join.synced);
  EXPECT_EQ(join.blocks, 4 * blocks);
  EXPECT_EQ(join.errors, 0u);
  EXPECT_EQ(join.answered, join.latencies.size());
  EXPECT_GE(join.answered, 4 * ((blocks + 63) / 64));
  EXPECT_GT(join.latency(0.99), 0);
  EXPECT_LE(join.latency(0.5), join.latency(0.99));
  EXPECT_GT(join.bytes, join.blocks * 8);

  // Steady: nothing changes, every answer is empty; then a refinement reaches every viewer.
  options.until_synced = false;
  options.duration = std::chrono::milliseconds(300);
  const auto idle = viewers.run(options);
  EXPECT_EQ(idle.blocks, 0u);
  EXPECT_EQ(idle.empty_batches, idle.answered);
  EXPECT_GT(idle.answered, 4u * 20);

  uint64_t sequence = record_batches(model, 200).size() + 1;
  const TsdfMap refined = make_model(52);
  for (const auto& batch : record_batches(refined, 200)) source->send_blocks(sequence++, batch, codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(source->wait_ack(sequence - 1));
  McMap changed;
  const McMap before = convert_model(model);
  for (const auto& [k, b] : convert_model(refined)) {
    if (!before.count(k) || !same_bytes(before.at(k), b)) changed[k] = b;
  }
  ASSERT_FALSE(changed.empty());
  options.until_synced = true;
  options.duration = std::chrono::seconds(20);
  const auto update = viewers.run(options);
  EXPECT_TRUE(update.synced);
  EXPECT_EQ(update.blocks, 4 * changed.size());
}

TEST(BenchClientTest, SharedConnectionUsesOneSocket) {
  model_server::ModelServer server(test_config());
  server.start();
  auto channel = channel_to(server.port());
  auto source = ingest(channel, "shared", record_batches(make_model(53), 400));
  explore_bench::BenchOptions options;
  options.channel.target = "127.0.0.1:" + std::to_string(server.port());
  options.scene = "shared";
  options.viewers = 3;
  options.own_connections = false;
  explore_bench::BenchViewers viewers(options);
  EXPECT_EQ(connections_to(server.port()), 2u);  // the viewers' one, the ingest's one
  EXPECT_THROW(explore_bench::run_bench([&] {
                 auto o = options;
                 o.scene = "missing";
                 return o;
               }()),
               Error);
}

}  // namespace
}  // namespace slamcast::test
