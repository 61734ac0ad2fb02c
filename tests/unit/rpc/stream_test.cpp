// Bounded bidirectional streams on real loopback servers: ordering, backpressure with a slow
// reader, cancellation, shutdown in the middle of a stream, errors, half-close.

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <thread>

#include <grpcpp/create_channel.h>
#include <grpcpp/generic/async_generic_service.h>
#include <grpcpp/security/credentials.h>

#include "pipe_service.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/stream.h"

namespace slamcast::test {
namespace {

using namespace std::chrono_literals;
using rpc::SendResult;

template <class Predicate>
bool eventually(Predicate predicate, std::chrono::milliseconds timeout = 10s) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!predicate()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(2ms);
  }
  return true;
}

class StreamTest : public ::testing::Test {
 protected:
  void start_server(rpc::QueueLimits limits, std::chrono::milliseconds drain_timeout = 2s) {
    service_ = std::make_unique<PipeService>(limits);
    rpc::ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.announce = false;
    options.drain_timeout = drain_timeout;
    server_ = std::make_unique<rpc::ServerRunner>(options);
    server_->add_service(service_.get(), Pipe::service_full_name());
    server_->start();
    grpc::ChannelArguments args;
    // No BDP probing: keeps HTTP/2 windows small so that a slow reader pushes back quickly.
    args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
    channel_ = grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(server_->port()),
                                         grpc::InsecureChannelCredentials(), args);
    stub_ = Pipe::NewStub(channel_);
  }

  void TearDown() override {
    if (server_) server_->shutdown();
  }

  std::shared_ptr<PipeClient> open(rpc::QueueLimits limits = {}, bool slow = false) {
    auto client = std::make_shared<PipeClient>(limits, slow);
    client->open(*stub_);
    return client;
  }

  std::unique_ptr<PipeService> service_;
  std::unique_ptr<rpc::ServerRunner> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<Pipe::Stub> stub_;
};

TEST(OutboundQueue, OneWriteInFlightAndBound) {
  rpc::detail::OutboundQueue<Chunk> queue({3, 0});
  const Chunk* write_now = nullptr;
  Chunk a = command(Chunk::NONE, 0, 0, 1), b = command(Chunk::NONE, 0, 0, 2), c = command(Chunk::NONE, 0, 0, 3);
  Chunk d = command(Chunk::NONE, 0, 0, 4);
  ASSERT_EQ(queue.push(a, &write_now), SendResult::kQueued);
  ASSERT_NE(write_now, nullptr);
  EXPECT_EQ(write_now->sequence(), 1u);
  ASSERT_EQ(queue.push(b, &write_now), SendResult::kQueued);
  EXPECT_EQ(write_now, nullptr);  // one write in flight
  ASSERT_EQ(queue.push(c, &write_now), SendResult::kQueued);
  EXPECT_EQ(queue.push(d, &write_now), SendResult::kFull);
  EXPECT_EQ(d.sequence(), 4u);  // left with the caller
  auto after = queue.write_done(true);
  ASSERT_NE(after.next, nullptr);
  EXPECT_EQ(after.next->sequence(), 2u);
  EXPECT_FALSE(after.writable);  // 2 queued > 3 / 2
  after = queue.write_done(true);
  EXPECT_EQ(after.next->sequence(), 3u);
  EXPECT_TRUE(after.writable);  // drained to half after a kFull
  after = queue.write_done(true);
  EXPECT_TRUE(after.idle);
  EXPECT_FALSE(after.writable);  // reported once
  EXPECT_EQ(queue.peak(), 3u);
}

TEST(OutboundQueue, ByteLimitAcceptsOneLargeMessage) {
  rpc::detail::OutboundQueue<Chunk> queue({100, 1000});
  const Chunk* write_now = nullptr;
  Chunk big;
  big.set_data(std::string(5000, 'b'));
  Chunk small;
  small.set_data("s");
  const size_t small_bytes = rpc::wire_size(small);
  EXPECT_EQ(queue.push(big, &write_now), SendResult::kQueued);
  EXPECT_EQ(queue.push(small, &write_now), SendResult::kFull);
  queue.write_done(true);
  EXPECT_EQ(queue.push(small, &write_now), SendResult::kQueued);
  EXPECT_EQ(queue.bytes(), small_bytes);
}

TEST(OutboundQueue, DropPendingKeepsTheMessageInFlight) {
  rpc::detail::OutboundQueue<Chunk> queue({10, 0});
  const Chunk* write_now = nullptr;
  for (int i = 0; i < 5; ++i) {
    Chunk c = command(Chunk::NONE, 0, 0, static_cast<uint64_t>(i));
    queue.push(c, &write_now);
  }
  queue.drop_pending();
  EXPECT_EQ(queue.size(), 1u);
  EXPECT_EQ(queue.front()->sequence(), 0u);
  Chunk late;
  EXPECT_EQ(queue.push(late, &write_now), SendResult::kClosed);
  EXPECT_TRUE(queue.write_done(true).idle);
}

TEST(OutboundQueue, FailedWriteClosesAndDrops) {
  rpc::detail::OutboundQueue<Chunk> queue({10, 0});
  const Chunk* write_now = nullptr;
  for (int i = 0; i < 3; ++i) {
    Chunk c;
    queue.push(c, &write_now);
  }
  const auto after = queue.write_done(false);
  EXPECT_TRUE(after.idle);
  EXPECT_EQ(after.next, nullptr);
  EXPECT_TRUE(queue.closed());
  EXPECT_EQ(queue.size(), 0u);
}

TEST_F(StreamTest, ManyMessagesArriveInOrder) {
  start_server({16, 0});
  auto client = open();
  constexpr uint32_t kCount = 20000;
  ASSERT_EQ(client->send(command(Chunk::PRODUCE, kCount, 64)), SendResult::kQueued);
  const grpc::Status status = client->wait();
  ASSERT_TRUE(status.ok()) << status.error_message();
  const auto sequences = client->sequences();
  ASSERT_EQ(sequences.size(), kCount);
  for (uint32_t i = 0; i < kCount; ++i) ASSERT_EQ(sequences[i], i);
  EXPECT_TRUE(eventually([&] { return service_->stats.done.load() == 1; }));
  EXPECT_LE(service_->stats.peak_queued.load(), 16u);
}

TEST_F(StreamTest, SlowReaderGetsBackpressureWithinTheBound) {
  constexpr size_t kLimit = 8;
  start_server({kLimit, 0});
  auto client = open({}, /*slow=*/true);
  constexpr uint32_t kCount = 400;
  constexpr uint32_t kSize = 32 * 1024;  // 12.5 MiB in all: far more than the transport buffers
  ASSERT_EQ(client->send(command(Chunk::PRODUCE, kCount, kSize)), SendResult::kQueued);
  std::atomic<bool> stop{false};
  std::thread reader([&] {
    while (!stop.load() && !client->done()) {
      client->resume_reads();
      std::this_thread::sleep_for(500us);
    }
  });
  const grpc::Status status = client->wait();
  stop = true;
  reader.join();
  ASSERT_TRUE(status.ok()) << status.error_message();
  const auto sequences = client->sequences();
  ASSERT_EQ(sequences.size(), kCount);
  for (uint32_t i = 0; i < kCount; ++i) ASSERT_EQ(sequences[i], i);
  EXPECT_GT(service_->stats.full.load(), 0) << "the producer never saw the queue full";
  EXPECT_TRUE(eventually([&] { return service_->stats.done.load() == 1; }));
  EXPECT_LE(service_->stats.peak_queued.load(), kLimit);
}

TEST_F(StreamTest, ClientQueueIsBoundedAndEchoesComeBack) {
  start_server({256, 0});
  constexpr int kClients = 6;
  constexpr int kMessages = 2000;
  std::vector<std::shared_ptr<PipeClient>> clients;
  for (int i = 0; i < kClients; ++i) clients.push_back(open({4, 0}));
  std::vector<std::thread> senders;
  for (auto& client : clients) {
    senders.emplace_back([&client] {
      for (int m = 0; m < kMessages; ++m) {
        Chunk chunk = command(Chunk::ECHO, 0, 0, static_cast<uint64_t>(m));
        chunk.set_data(std::string(512, 'e'));
        ASSERT_EQ(client->send_waiting(std::move(chunk)), SendResult::kQueued);
      }
      client->writes_done();
    });
  }
  for (auto& t : senders) t.join();
  for (auto& client : clients) {
    const grpc::Status status = client->wait();
    ASSERT_TRUE(status.ok()) << status.error_message();
    const auto sequences = client->sequences();
    ASSERT_EQ(sequences.size(), static_cast<size_t>(kMessages));
    for (int m = 0; m < kMessages; ++m) ASSERT_EQ(sequences[m], static_cast<uint64_t>(m));
    EXPECT_LE(client->peak_queued(), 4u);
  }
  EXPECT_GT(clients[0]->full_count() + clients[1]->full_count() + clients[2]->full_count(), 0)
      << "4-message client queues never filled up";
}

TEST_F(StreamTest, HalfCloseFlushesQueuedMessagesBeforeOk) {
  start_server({1024, 0});
  auto client = open({1024, 0});
  for (int m = 0; m < 300; ++m) {
    ASSERT_EQ(client->send(command(Chunk::ECHO, 0, 0, static_cast<uint64_t>(m))), SendResult::kQueued);
  }
  client->writes_done();
  EXPECT_EQ(client->send(command(Chunk::ECHO)), SendResult::kClosed);
  const grpc::Status status = client->wait();
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(client->received(), 300u);
}

TEST_F(StreamTest, ClientCancellationEndsTheServerStream) {
  start_server({8, 0});
  auto client = open({}, /*slow=*/true);
  ASSERT_EQ(client->send(command(Chunk::PRODUCE, 0, 1024)), SendResult::kQueued);  // endless
  for (int i = 0; i < 10; ++i) {
    ASSERT_TRUE(client->wait_received(static_cast<size_t>(i + 1)));
    client->resume_reads();
  }
  std::shared_ptr<PipeStream> server_stream;
  service_->streams.for_each([&](PipeStream& s) {
    server_stream = std::static_pointer_cast<PipeStream>(s.shared_from_this());
  });
  ASSERT_TRUE(server_stream);
  client->cancel();
  const grpc::Status status = client->wait();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::CANCELLED);
  EXPECT_TRUE(eventually([&] { return service_->stats.done.load() == 1; }));
  EXPECT_EQ(service_->stats.cancelled.load(), 1);
  EXPECT_TRUE(server_stream->cancelled());
  EXPECT_EQ(server_stream->push(1), SendResult::kClosed);  // a producer holding it is refused
  server_stream.reset();
  EXPECT_TRUE(eventually([&] { return service_->stats.alive.load() == 0; }));
}

TEST_F(StreamTest, CancelWhilePausedEndsTheCall) {
  start_server({8, 0});
  auto client = open({}, /*slow=*/true);
  ASSERT_EQ(client->send(command(Chunk::PRODUCE, 0, 256)), SendResult::kQueued);
  ASSERT_TRUE(client->wait_received(1));  // now paused, no read in flight
  client->cancel();
  const auto status = client->wait_for(10s);
  ASSERT_TRUE(status.has_value()) << "a paused, cancelled call never ended";
  EXPECT_EQ(status->error_code(), grpc::StatusCode::CANCELLED);
  EXPECT_TRUE(eventually([&] { return service_->stats.alive.load() == 0; }));
}

TEST_F(StreamTest, HandlerErrorBecomesTheStatus) {
  start_server({8, 0});
  auto client = open();
  ASSERT_EQ(client->send(command(Chunk::FAIL)), SendResult::kQueued);
  const grpc::Status status = client->wait();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(status.error_message(), "chunk rejected");
}

TEST_F(StreamTest, DrainHookFinishesOpenStreamsWithUnavailable) {
  start_server({8, 0}, /*drain_timeout=*/20s);
  server_->add_drain_hook(
      [this] { service_->streams.finish_all(grpc::Status(grpc::StatusCode::UNAVAILABLE, "draining")); });
  std::vector<std::shared_ptr<PipeClient>> clients;
  for (int i = 0; i < 4; ++i) {
    clients.push_back(open());
    ASSERT_EQ(clients.back()->send(command(Chunk::HOLD)), SendResult::kQueued);
  }
  ASSERT_TRUE(eventually([&] { return service_->streams.open() == 4; }));
  const auto start = std::chrono::steady_clock::now();
  server_->shutdown();
  EXPECT_LT(std::chrono::steady_clock::now() - start, 5s) << "the drain waited for its deadline";
  for (auto& client : clients) {
    const grpc::Status status = client->wait();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE);
    EXPECT_EQ(status.error_message(), "draining");
  }
  EXPECT_EQ(service_->stats.done.load(), 4);
}

TEST_F(StreamTest, ShutdownMidStreamCancelsAfterTheDeadline) {
  start_server({8, 0}, /*drain_timeout=*/300ms);
  auto holding = open();
  ASSERT_EQ(holding->send(command(Chunk::HOLD)), SendResult::kQueued);
  auto producing = open({}, /*slow=*/true);
  ASSERT_EQ(producing->send(command(Chunk::PRODUCE, 0, 4096)), SendResult::kQueued);
  ASSERT_TRUE(producing->wait_received(1));
  ASSERT_TRUE(eventually([&] { return service_->stats.started.load() == 2; }));
  const auto start = std::chrono::steady_clock::now();
  server_->shutdown();
  const auto took = std::chrono::steady_clock::now() - start;
  EXPECT_GE(took, 250ms);
  EXPECT_LT(took, 5s);
  EXPECT_FALSE(holding->wait().ok());
  // A paused reader learns that the call ended when it reads again.
  while (!producing->done()) {
    producing->resume_reads();
    std::this_thread::sleep_for(1ms);
  }
  EXPECT_FALSE(producing->wait().ok());
  EXPECT_EQ(service_->stats.done.load(), 2);
  EXPECT_EQ(service_->stats.alive.load(), 0);
}

TEST_F(StreamTest, ProducerThreadsRacingWithTheEnd) {
  // Producers outside any reaction keep sending while the client cancels: every send is
  // either queued or refused, nothing crashes, the stream object outlives its producers.
  start_server({32, 0});
  for (int round = 0; round < 20; ++round) {
    auto client = open();
    ASSERT_EQ(client->send(command(Chunk::HOLD)), SendResult::kQueued);
    ASSERT_TRUE(eventually([&] { return service_->streams.open() == 1; }));
    std::shared_ptr<PipeStream> server_stream;
    service_->streams.for_each([&](PipeStream& s) {
      if (!s.closed()) server_stream = std::static_pointer_cast<PipeStream>(s.shared_from_this());
    });
    ASSERT_TRUE(server_stream);
    std::atomic<bool> stop{false};
    std::vector<std::thread> producers;
    for (int p = 0; p < 2; ++p) {
      producers.emplace_back([&] {
        uint64_t sequence = 0;
        while (!stop.load()) {
          if (server_stream->push(sequence++) == SendResult::kClosed) break;
        }
      });
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(round % 5));
    client->cancel();
    EXPECT_EQ(client->wait().error_code(), grpc::StatusCode::CANCELLED);
    stop = true;
    for (auto& t : producers) t.join();
    server_stream.reset();
    ASSERT_TRUE(eventually([&] { return service_->stats.alive.load() == 0; }));
  }
}

TEST_F(StreamTest, ReadsPausedAndResumedElsewhereRacingWithTheEnd) {
  // A service thread pauses and resumes reads (flow control from a pool) while the client
  // half-closes or cancels: the read that resume_reads() starts outside a reaction and the
  // Finish of the ending call must not cross (Finish exactly once, after the last StartRead),
  // and every call ends and is destroyed.
  start_server({32, 0});
  for (int round = 0; round < 40; ++round) {
    const int done_before = service_->stats.done.load();
    auto client = open();
    ASSERT_EQ(client->send(command(Chunk::HOLD)), SendResult::kQueued);
    ASSERT_TRUE(eventually([&] { return service_->streams.open() == 1; }));
    std::shared_ptr<PipeStream> server_stream;
    service_->streams.for_each([&](PipeStream& s) {
      if (!s.closed()) server_stream = std::static_pointer_cast<PipeStream>(s.shared_from_this());
    });
    ASSERT_TRUE(server_stream);
    std::atomic<bool> stop{false};
    std::thread toggler([&] {
      while (!stop.load()) {
        server_stream->pause_reads();
        std::this_thread::yield();
        server_stream->resume_reads();
      }
      server_stream->resume_reads();
    });
    for (int i = 0; i < 50; ++i) {
      if (client->send(command(Chunk::NONE, 0, 0, static_cast<uint64_t>(i))) != SendResult::kQueued) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(round % 4));
    const bool cancel = round % 2 == 0;
    if (cancel) {
      client->cancel();
    } else {
      client->writes_done();
    }
    // The toggler stops once the server side is over, so a half-close is always read.
    ASSERT_TRUE(eventually([&] { return server_stream->closed(); })) << "round " << round;
    stop = true;
    toggler.join();
    const auto status = client->wait_for(10s);
    ASSERT_TRUE(status.has_value()) << "round " << round;
    if (!cancel) {
      EXPECT_TRUE(status->ok()) << status->error_message();
    }
    server_stream.reset();
    ASSERT_TRUE(eventually([&] { return service_->stats.done.load() == done_before + 1; })) << "round " << round;
    ASSERT_TRUE(eventually([&] { return service_->stats.alive.load() == 0; })) << "round " << round;
  }
}

// A client whose hook fails ends its own call with the hook's status.
class FailingClient : public rpc::ClientBidiStream<Chunk, Chunk> {
 protected:
  void on_message(Chunk&) override { throw Error(ErrorCode::kDataLoss, "corrupt batch"); }
};

TEST_F(StreamTest, ClientHookErrorEndsTheCallWithItsStatus) {
  start_server({8, 0});
  auto client = std::make_shared<FailingClient>();
  client->start([this](grpc::ClientContext* context, grpc::ClientBidiReactor<Chunk, Chunk>* reactor) {
    stub_->async()->Stream(context, reactor);
  });
  ASSERT_EQ(client->send(command(Chunk::PRODUCE, 0, 128)), SendResult::kQueued);
  const grpc::Status status = client->wait();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::DATA_LOSS);
  EXPECT_EQ(status.error_message(), "corrupt batch");
  EXPECT_EQ(client->send(command(Chunk::ECHO)), SendResult::kClosed);
  EXPECT_TRUE(eventually([&] { return service_->stats.cancelled.load() == 1 && service_->stats.alive.load() == 0; }));
}

// Relays see serialized bytes only: a generic service echoing ByteBuffers with the same
// bounded-queue stream, driven by a typed client.
class ByteEcho : public rpc::ServerBidiStream<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  ByteEcho(grpc::CallbackServerContext* context, std::string* method)
      : ServerBidiStream(context, {4, 1 << 20}), method_(method) {
    *method_ = static_cast<grpc::GenericCallbackServerContext*>(context)->method();
  }

 protected:
  void on_message(grpc::ByteBuffer& buffer) override {
    std::lock_guard lock(mutex_);
    if (send(std::move(buffer)) == SendResult::kFull) {
      pending_ = std::move(buffer);
      pause_reads();
    }
  }
  void on_writable() override {
    std::lock_guard lock(mutex_);
    if (pending_ && send(std::move(*pending_)) == SendResult::kQueued) {
      pending_.reset();
      resume_reads();
    }
  }

 private:
  std::string* method_;
  std::mutex mutex_;
  std::optional<grpc::ByteBuffer> pending_;
};

class ByteEchoService : public grpc::CallbackGenericService {
 public:
  grpc::ServerGenericBidiReactor* CreateReactor(grpc::GenericCallbackServerContext* context) override {
    return rpc::start_stream<ByteEcho>(context, &method).get();
  }
  std::string method;
};

TEST(GenericStream, RelaysBytesWithBackpressure) {
  ByteEchoService service;
  rpc::ServerOptions options;
  options.listen = "127.0.0.1:0";
  options.announce = false;
  rpc::ServerRunner server(options);
  server.add_generic_service(&service);
  server.start();
  auto stub = Pipe::NewStub(grpc::CreateChannel("127.0.0.1:" + std::to_string(server.port()),
                                                grpc::InsecureChannelCredentials()));
  auto client = std::make_shared<PipeClient>(rpc::QueueLimits{8, 0});
  client->open(*stub);
  constexpr int kMessages = 3000;
  for (int m = 0; m < kMessages; ++m) {
    Chunk chunk = command(Chunk::ECHO, 0, 0, static_cast<uint64_t>(m));
    chunk.set_data(std::string(4096, 'r'));
    ASSERT_EQ(client->send_waiting(std::move(chunk)), SendResult::kQueued);
  }
  client->writes_done();
  const grpc::Status status = client->wait();
  ASSERT_TRUE(status.ok()) << status.error_message();
  const auto sequences = client->sequences();
  ASSERT_EQ(sequences.size(), static_cast<size_t>(kMessages));
  for (int m = 0; m < kMessages; ++m) ASSERT_EQ(sequences[m], static_cast<uint64_t>(m));
  EXPECT_EQ(service.method, "/slamcast.test.Pipe/Stream");
  server.shutdown();
}

}  // namespace
}  // namespace slamcast::test
