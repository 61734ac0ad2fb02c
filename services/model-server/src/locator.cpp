#include "locator.h"

#include <algorithm>

#include <spdlog/spdlog.h>

#include "handoff.h"
#include "relay.h"
#include "slamcast/core/error.h"
#include "slamcast/rpc/happens_before.h"
#include "slamcast/rpc/scene_id.h"

namespace slamcast::model_server {
namespace {

constexpr size_t kMaxSender = 256;
constexpr uint32_t kMaxValidForMs = 600000;
// Answers kept at most; beyond, the expired ones go, then all.
constexpr size_t kMaxAnswers = 4096;

}  // namespace

// One FindScene call to one peer.
struct SceneLocator::Query {
  std::string scene;
  std::string peer;
  std::unique_ptr<v1::Ingest::Stub> stub;
  grpc::ClientContext context;
  v1::FindSceneRequest request;
  v1::FindSceneResponse response;
};

SceneLocator::SceneLocator(const PeerRing& peers, rpc::ChannelPool& channels, ServerMetrics& metrics)
    : peers_(peers), channels_(channels), metrics_(metrics) {}

SceneLocator::~SceneLocator() { stop(); }

void SceneLocator::stop() {
  std::unique_lock lock(mutex_);
  stopping_ = true;
  for (const auto& query : in_flight_) {
    const rpc::GrpcCode grpc;
    query->context.TryCancel();
  }
  idle_.wait(lock, [&] { return in_flight_.empty(); });
}

void SceneLocator::locate(const std::string& scene, Done done) {
  const auto now = Clock::now();
  std::vector<std::shared_ptr<Query>> queries;
  grpc::Status status;
  {
    std::lock_guard lock(mutex_);
    if (const auto it = announced_.find(scene); it != announced_.end() && now < it->second.until) {
      metrics_.lookups_arriving.Increment();
      status = grpc::Status(grpc::StatusCode::UNAVAILABLE, kSceneArriving);
    } else if (const auto known = answers_.find(scene); known != answers_.end() && now < known->second.until) {
      status = known->second.status;
    } else if (auto lookup = lookups_.find(scene); lookup != lookups_.end()) {
      lookup->second.waiting.push_back(std::move(done));  // the round in flight answers it too
      return;
    } else {
      const auto ring = peers_.ring();
      std::vector<std::string> others = peers_.others();
      if (stopping_ || others.empty()) {
        metrics_.lookups_not_found.Increment();
        status = grpc::Status(grpc::StatusCode::NOT_FOUND, "scene '" + scene + "' is not held by this server" +
                                                               (ring ? "" : " (its --peers ring is not resolved yet)"));
      } else if (lookups_.size() >= kMaxLookups) {
        metrics_.lookups_busy.Increment();
        status = grpc::Status(grpc::StatusCode::UNAVAILABLE,
                              "scene '" + scene + "' is not held by this server, which is busy asking the others for "
                              "other scenes; retry in a moment");
      } else {
        Lookup& fresh = lookups_[scene];
        fresh.waiting.push_back(std::move(done));
        fresh.outstanding = others.size();
        fresh.asked = others.size();
        for (auto& peer : others) {
          auto query = std::make_shared<Query>();
          query->scene = scene;
          query->peer = std::move(peer);
          query->request.set_scene_id(scene);
          query->context.set_deadline(std::chrono::system_clock::now() + kDeadline);
          query->context.set_wait_for_ready(false);
          in_flight_.push_back(query);
          queries.push_back(std::move(query));
        }
      }
    }
  }
  if (queries.empty()) {
    done(status);
    return;
  }
  for (const auto& query : queries) {
    try {
      query->stub = v1::Ingest::NewStub(channels_.get(query->peer));
      SLAMCAST_HAPPENS_BEFORE(query.get());  // gRPC calls back after the call started (rpc/happens_before.h)
      const rpc::GrpcCode grpc;
      query->stub->async()->FindScene(&query->context, &query->request, &query->response,
                                      [this, query](grpc::Status result) {
                                        const rpc::OurCode checked;
                                        SLAMCAST_HAPPENS_AFTER(query.get());
                                        answered(query, result);
                                      });
    } catch (const std::exception& e) {
      answered(query, grpc::Status(grpc::StatusCode::INTERNAL, e.what()));
    }
  }
}

void SceneLocator::answered(const std::shared_ptr<Query>& query, const grpc::Status& status) {
  std::vector<Done> waiting;
  grpc::Status verdict_status;
  {
    std::lock_guard lock(mutex_);
    const auto lookup = lookups_.find(query->scene);
    if (lookup != lookups_.end()) {
      Lookup& l = lookup->second;
      if (!status.ok()) {
        ++l.unanswered;
        metrics_.peer_queries_failed.Increment();
        spdlog::debug("scene {}: {} did not say whether it holds the scene: {} {}", query->scene, query->peer,
                      static_cast<int>(status.error_code()), status.error_message());
      } else if (query->response.held()) {
        l.held = true;
        spdlog::info("scene {}: a viewer asked here; {} holds it (revision {}, {} blocks{})", query->scene, query->peer,
                     query->response.revision(), query->response.tsdf_blocks(),
                     query->response.capture_active() ? ", a capture streams there" : "");
      }
      if (--l.outstanding == 0) {
        verdict_status = verdict(query->scene, l);
        waiting = std::move(l.waiting);
        lookups_.erase(lookup);
        if (answers_.size() >= kMaxAnswers) {
          const auto now = Clock::now();
          std::erase_if(answers_, [&](const auto& entry) { return now >= entry.second.until; });
          if (answers_.size() >= kMaxAnswers) answers_.clear();
        }
        answers_[query->scene] = Answer{verdict_status, Clock::now() + kCacheTtl};
      }
    }
    std::erase(in_flight_, query);
    if (in_flight_.empty()) idle_.notify_all();
  }
  for (auto& done : waiting) done(verdict_status);
}

grpc::Status SceneLocator::verdict(const std::string& scene, const Lookup& lookup) const {
  if (lookup.held) {
    metrics_.lookups_held.Increment();
    return grpc::Status(grpc::StatusCode::UNAVAILABLE, kSceneHeldElsewhere);
  }
  metrics_.lookups_not_found.Increment();
  std::string text = "scene '" + scene + "' is not held by this server nor by the " +
                     std::to_string(lookup.asked - lookup.unanswered) + " other model servers it asked that answered";
  if (lookup.unanswered > 0) {
    text += " (" + std::to_string(lookup.unanswered) + " did not answer within " +
            std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(kDeadline).count()) + " ms)";
  }
  return grpc::Status(grpc::StatusCode::NOT_FOUND, text);
}

size_t SceneLocator::announce(const v1::AnnounceHandoffsRequest& request, Clock::time_point now) {
  auto bad = [](const std::string& what) { throw Error(ErrorCode::kInvalidArgument, what); };
  if (request.sender().empty() || request.sender().size() > kMaxSender) {
    bad("sender must hold 1 to " + std::to_string(kMaxSender) + " characters");
  }
  if (request.handoffs().empty()) bad("an announcement needs at least one handoff");
  if (request.handoffs_size() > static_cast<int>(kMaxAnnouncedPerCall)) {
    bad("at most " + std::to_string(kMaxAnnouncedPerCall) + " handoffs per announcement");
  }
  if (request.valid_for_ms() == 0 || request.valid_for_ms() > kMaxValidForMs) {
    bad("valid_for_ms must be in [1, " + std::to_string(kMaxValidForMs) + "]");
  }
  for (const auto& handoff : request.handoffs()) {
    rpc::require_valid_scene_id(handoff.scene_id());
    if (handoff.revision() == 0) bad("scene '" + handoff.scene_id() + "': revision must be > 0");
  }
  const auto until = now + std::chrono::milliseconds(request.valid_for_ms());
  std::lock_guard lock(mutex_);
  if (announced_.size() + static_cast<size_t>(request.handoffs_size()) > kMaxAnnounced) {
    std::erase_if(announced_, [&](const auto& entry) { return now >= entry.second.until; });
    if (announced_.size() + static_cast<size_t>(request.handoffs_size()) > kMaxAnnounced) {
      throw Error(ErrorCode::kResourceExhausted,
                  "this server keeps " + std::to_string(announced_.size()) + " announced handoffs already");
    }
  }
  for (const auto& handoff : request.handoffs()) {
    auto [it, fresh] = announced_.insert_or_assign(handoff.scene_id(), Announced{request.sender(), handoff.revision(), until});
    if (fresh) {
      spdlog::info("scene {}: {} announces its handoff here (revision {})", handoff.scene_id(), request.sender(),
                   handoff.revision());
    }
    answers_.erase(handoff.scene_id());  // an answer from before is out of date
  }
  return static_cast<size_t>(request.handoffs_size());
}

void SceneLocator::expire(Clock::time_point now) {
  std::lock_guard lock(mutex_);
  std::erase_if(announced_, [&](const auto& entry) { return now >= entry.second.until; });
  std::erase_if(answers_, [&](const auto& entry) { return now >= entry.second.until; });
}

}  // namespace slamcast::model_server
