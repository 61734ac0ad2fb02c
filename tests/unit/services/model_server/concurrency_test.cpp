// Races between the model server's streams: traffic between a viewer and the capture source in
// both directions at once, and acknowledgements when the scene's strand holds other work.

#include <gtest/gtest.h>

#include <future>
#include <thread>

#include "slamcast/model_server/scene.h"
#include "support.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

// Sends, waiting while the call's queue is full (the stress loops outrun the network).
template <class Stream, class Message>
void send_when_room(Stream& stream, Message message) {
  using Base = rpc::ClientBidiStream<typename Stream::RequestType, typename Stream::ResponseType>;
  for (;;) {
    const rpc::SendResult result = stream.Base::send(std::move(message));
    if (result == rpc::SendResult::kQueued) return;
    if (result == rpc::SendResult::kClosed) throw std::runtime_error("the call ended");
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
}

size_t textures_at(Viewer& viewer) {
  size_t n = 0;
  for (const auto& m : viewer.others()) n += m.has_texture() ? 1 : 0;
  return n;
}

// A viewer's texture requests go to the source while the source's images go to the viewer, each
// on its own reaction thread. Each stream used to hold its lock while the relay delivered to the
// other one, so the two could wait for each other forever.
TEST(ModelServerConcurrencyTest, TextureTrafficBothWaysAtOnceDoesNotDeadlock) {
  auto server = std::make_unique<model_server::ModelServer>(test_config());
  server->start();
  auto channel = channel_to(server->port());
  auto source = ingest(channel, "both-ways", record_batches(make_model(31), 400));
  auto viewer = std::make_shared<Viewer>();
  viewer->open(channel_to(server->port()), "both-ways");
  ASSERT_TRUE(viewer->welcome());

  constexpr int rounds = 3000;
  constexpr int kAhead = 128;  // in flight per direction: under every queue's limit
  std::atomic<int> asked{0}, shown{0};
  std::atomic<bool> stuck{false};
  auto wait_for = [&](auto caught_up) {
    const auto deadline = std::chrono::steady_clock::now() + 10s;
    while (!caught_up()) {
      if (std::chrono::steady_clock::now() > deadline) {
        stuck = true;
        return false;
      }
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    return true;
  };
  std::atomic<size_t> requests_at_source{0};
  std::thread asks([&] {
    for (int i = 1; i <= rounds && !stuck; ++i) {
      v1::ExploreRequest ask;
      ask.mutable_texture_request()->set_request_id(static_cast<uint64_t>(i));
      send_when_room(*viewer, std::move(ask));
      asked = i;
      if (i % 32 == 0) {
        wait_for([&] {
          while (source->next_texture_request(0ms)) ++requests_at_source;
          return static_cast<int>(requests_at_source.load()) + kAhead > i;
        });
      }
    }
  });
  std::thread images([&] {
    v1::IngestRequest image;
    auto* texture = image.mutable_texture();
    texture->set_request_id(0);  // to every viewer
    texture->mutable_image()->set_codec(v1::COLOR_CODEC_RAW_RGB8);
    texture->mutable_image()->set_width(2);
    texture->mutable_image()->set_height(1);
    texture->mutable_image()->set_data(std::string(6, '\x40'));
    for (int i = 1; i <= rounds && !stuck; ++i) {
      send_when_room(*source, image);
      shown = i;
      if (i % 32 == 0) wait_for([&] { return static_cast<int>(textures_at(*viewer)) + kAhead > i; });
    }
  });
  asks.join();
  images.join();
  EXPECT_FALSE(stuck) << "traffic stopped after " << asked << " texture requests and " << shown << " images";
  if (stuck) {
    // A deadlocked server cannot shut down: leave it to the process exit, the failure is reported.
    (void)server.release();
    return;
  }
  EXPECT_TRUE(eventually([&] {
    while (source->next_texture_request(0ms)) ++requests_at_source;
    return requests_at_source.load() == static_cast<size_t>(rounds) && textures_at(*viewer) == static_cast<size_t>(rounds);
  }));
  // Both calls still work.
  const auto answer = viewer->request(16);
  ASSERT_TRUE(answer);
  EXPECT_TRUE(answer->has_blocks());
  viewer->writes_done();
  EXPECT_TRUE(viewer->wait().ok());
  source->writes_done();
  EXPECT_TRUE(source->wait().ok());
}

// Group commit: a sequence applied while more work waits on the strand is synced later. When
// that work applies nothing (a snapshot cut, another call's hello), the sequence must still be
// synced and acknowledged: it may be the source's last message (EndOfScene).
TEST(ModelServerConcurrencyTest, TheLastSequenceIsAcknowledgedWhenOtherStrandWorkFollowsIt) {
  TempDir dir;
  model_server::ModelServer server(test_config(dir.path()));
  server.start();
  const auto batches = record_batches(make_model(32), 200);
  ASSERT_GE(batches.size(), 2u);
  auto source = std::make_shared<IngestClient>();
  source->open(channel_to(server.port()), "strand");
  ASSERT_TRUE(source->welcome());
  source->send_blocks(1, batches[0], codec::CodecId::kTsdfShuffleZstd);
  ASSERT_TRUE(source->wait_ack(1));
  const auto scene = server.scenes().find("strand");
  ASSERT_TRUE(scene);

  // Hold the strand, queue sequence 2 and then a job that applies nothing behind it.
  std::promise<void> started, release;
  auto released = release.get_future().share();
  scene->post([&started, released] {
    started.set_value();
    released.wait();
  });
  started.get_future().wait();
  source->send_end(2);
  ASSERT_TRUE(eventually([&] { return scene->queued_jobs() == 1; }));
  scene->post([] {});
  release.set_value();

  EXPECT_TRUE(source->wait_ack(2, 10s)) << "acknowledged: " << source->acked();
  source->writes_done();
  EXPECT_TRUE(source->wait().ok());
}

}  // namespace
}  // namespace slamcast::test
