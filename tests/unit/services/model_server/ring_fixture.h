#pragma once
// Model servers of a ring for the handoff tests: in-process servers on loopback with data
// directories, restartable on the same port, each reading the ring from a file that the test
// replaces (as a mounted ConfigMap is).

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "slamcast/rpc/routing.h"
#include "support.h"
#include "test_support.h"

namespace slamcast::test {

// A model server of the ring, with its data directory, restartable on the same port.
class Replica {
 public:
  using Tweak = std::function<void(model_server::ServerConfig&)>;
  Replica(std::string ring_file, Tweak tweak = {}) : ring_file_(std::move(ring_file)), tweak_(std::move(tweak)) {}
  ~Replica() { stop(); }

  // (Re)starts from the data directory; `with_ring` false: without --peers (no handoffs).
  void start(bool with_ring = true, const Tweak& extra = {}) {
    model_server::ServerConfig config = test_config(dir_.path());
    config.flags.server.listen = "127.0.0.1:" + std::to_string(port_);
    if (with_ring) {
      config.peers = "file:" + ring_file_;
      config.resolve_interval = 50ms;
      config.handoff_interval = 100ms;
    }
    if (tweak_) tweak_(config);
    if (extra) extra(config);
    server_ = std::make_unique<model_server::ModelServer>(config);
    server_->start();
    port_ = server_->port();
  }
  // Stops at once, as a killed process: a handoff in progress breaks off (what is stored stays).
  void stop() {
    if (!server_) return;
    server_->shutdown();
    server_.reset();
  }

  model_server::ModelServer& server() { return *server_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  std::shared_ptr<grpc::Channel> channel() const { return channel_to(port_); }
  std::filesystem::path scene_dir(const std::string& scene) const {
    return std::filesystem::path(dir_.path()) / "scenes" / scene;
  }
  std::shared_ptr<model_server::Scene> scene(const std::string& id) { return server_->scenes().find(id); }
  double metric(const std::string& name, const std::string& labels = "") {
    return metric_value(*server_, name, labels);
  }

 private:
  TempDir dir_;
  std::string ring_file_;
  Tweak tweak_;
  int port_ = 0;
  std::unique_ptr<model_server::ModelServer> server_;
};

class RingTest : public ::testing::Test {
 protected:
  // Replaces a ring file (a new file renamed over the old one); the default one: ring_.
  static void write_ring(const std::string& file, const std::vector<std::string>& addresses) {
    {
      std::ofstream out(file + ".new");
      for (const auto& address : addresses) out << address << "\n";
    }
    std::filesystem::rename(file + ".new", file);
  }
  void set_ring(const std::vector<std::string>& addresses) { write_ring(ring_, addresses); }

  // A scene id that `owner` owns in a ring of `addresses`.
  static std::string scene_of(const std::vector<std::string>& addresses, const std::string& owner,
                              const std::string& prefix = "handed-") {
    const rpc::HashRing ring(addresses);
    for (int i = 0;; ++i) {
      const std::string scene = prefix + std::to_string(i);
      if (ring.owner(scene) == owner) return scene;
    }
  }

  // A finished capture of `model` into the scene on `replica`; `before_end` runs before its
  // EndOfScene (camera updates, checks while the capture streams).
  static void seed(Replica& replica, const std::string& scene, const TsdfMap& model, const std::string& source,
                   float voxel = kVoxel, const std::function<void(IngestClient&)>& before_end = {}) {
    auto client = std::make_shared<IngestClient>();
    client->open(replica.channel(), scene, source, voxel, 4 * voxel);
    ASSERT_TRUE(client->welcome());
    uint64_t sequence = 0;
    for (const auto& batch : record_batches(model, 50)) {
      client->send_blocks(++sequence, batch, codec::CodecId::kTsdfShuffleZstd);
    }
    if (before_end) before_end(*client);
    client->send_end(++sequence);
    ASSERT_TRUE(client->wait_ack(sequence));
    client->writes_done();
    ASSERT_TRUE(client->wait().ok());
  }

  // The copy left `replica`: memory and data directory.
  static bool gone(Replica& replica, const std::string& scene) {
    return !replica.scene(scene) && !std::filesystem::exists(replica.scene_dir(scene));
  }

  // A viewer's hello on `replica` ends with this status (or is welcomed: OK).
  static grpc::Status viewer_status(Replica& replica, const std::string& scene) {
    auto viewer = std::make_shared<Viewer>();
    viewer->open(replica.channel(), scene);
    if (viewer->welcome(5s)) {
      viewer->cancel();
      return grpc::Status::OK;
    }
    return viewer->wait();
  }

  TempDir files_;
  const std::string ring_ = files_.path() + "/model-servers";
};

}  // namespace slamcast::test
