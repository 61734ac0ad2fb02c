#pragma once
// What the services and their streams share inside one model server.

#include <atomic>
#include <cstdint>
#include <mutex>
#include <random>
#include <string>

#include "slamcast/core/thread_pool.h"
#include "slamcast/rpc/auth.h"
#include "slamcast/model_server/config.h"
#include "slamcast/model_server/metrics.h"
#include "slamcast/model_server/scene_registry.h"

namespace slamcast::model_server {

// Session ids (random, unguessable) and peer / request ids (counters).
class IdSource {
 public:
  IdSource();
  std::string session_id();
  uint64_t next() { return next_.fetch_add(1, std::memory_order_relaxed); }

 private:
  std::mutex mutex_;
  std::mt19937_64 random_;
  std::atomic<uint64_t> next_{1};
};

class PeerRing;
class HandoffSender;
class SceneLocator;

struct ServiceContext {
  const ServerConfig& config;
  SceneRegistry& scenes;
  ServerMetrics& metrics;
  ThreadPool& pool;
  IdSource& ids;
  // Set: Ingest calls must carry an ingest token signed with it.
  const rpc::TokenSecret* ingest_secret = nullptr;
  // Set with --peers: the model-server ring (handoff hellos need this server to own the scene),
  // the sender of this server's handoffs (told when an Ingest call ends), and where viewers of
  // scenes this server does not hold learn whether they are on their way (ingest.proto, step 8).
  const PeerRing* peers = nullptr;
  HandoffSender* handoffs = nullptr;
  SceneLocator* locator = nullptr;
};

}  // namespace slamcast::model_server
