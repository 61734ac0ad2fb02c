#include "slamcast/model_server/server.h"

#include <condition_variable>
#include <future>
#include <latch>
#include <optional>
#include <thread>

#include <spdlog/spdlog.h>

#include <fstream>
#include <iterator>

#include "handoff.h"
#include "locator.h"
#include "relay.h"
#include "services.h"
#include "slamcast/rpc/address.h"
#include "slamcast/rpc/server.h"
#include "slamcast/rpc/tls.h"

namespace slamcast::model_server {
namespace {

constexpr auto kPeerInterval = std::chrono::milliseconds(33);  // PeerPoses at most ~30 Hz
constexpr auto kHousekeepingInterval = std::chrono::seconds(1);
constexpr auto kRequestTimeout = std::chrono::seconds(30);     // texture / reset answers

// Waits until every task queued on the pool so far has run: all workers meet at a barrier.
void wait_for_pool(ThreadPool& pool) {
  const size_t workers = pool.concurrency() - 1;
  if (workers == 0) return;
  std::latch all(static_cast<std::ptrdiff_t>(workers));
  std::vector<std::future<void>> done;
  for (size_t i = 0; i < workers; ++i) done.push_back(pool.submit([&all] { all.arrive_and_wait(); }));
  for (auto& f : done) f.wait();
}

size_t pool_threads(size_t configured) {
  // ThreadPool(n) starts n - 1 workers (the caller of parallel_for is the n-th); tasks need
  // at least one worker, or submit() would run them on the submitting (gRPC) thread.
  const size_t workers = configured != 0 ? configured : std::max<size_t>(2, std::thread::hardware_concurrency());
  return std::max<size_t>(workers, 1) + 1;
}

}  // namespace

IdSource::IdSource() : random_(std::random_device{}()) {}

std::string IdSource::session_id() {
  // 128 bits from the OS generator: session ids must not be guessable.
  std::random_device device;
  static constexpr char kHex[] = "0123456789abcdef";
  std::string id;
  id.reserve(32);
  for (int word = 0; word < 4; ++word) {
    uint32_t bits = device();
    for (int i = 0; i < 8; ++i, bits >>= 4) id.push_back(kHex[bits & 15]);
  }
  return id;
}

std::optional<rpc::TokenSecret> ingest_secret_of(const ServerConfig& config) {
  config.validate();  // the first thing built from the settings
  if (config.ingest_token_secret_file.empty()) return std::nullopt;
  return rpc::TokenSecret::from_file(config.ingest_token_secret_file);
}

bool binds_every_interface(const std::string& host) { return host.empty() || host == "0.0.0.0" || host == "::"; }

std::unique_ptr<PeerRing> peers_of(const ServerConfig& config) {
  if (config.peers.empty()) return nullptr;
  if (config.advertise_address.empty() && binds_every_interface(rpc::parse_host_port(config.flags.server.listen).host)) {
    throw Error(ErrorCode::kInvalidArgument,
                "--peers needs --advertise-address (this server's entry in the ring) when --listen binds every "
                "interface");
  }
  return std::make_unique<PeerRing>(config.peers, config.resolve_interval);
}

// The handoff calls' channels: TLS, client certificate and token as the flags say.
rpc::ChannelOptions peer_channel_options(const ServerConfig& config) {
  rpc::ChannelOptions options;
  options.max_message_bytes = config.flags.server.max_message_bytes;
  options.max_reconnect_backoff = std::chrono::seconds(2);
  config.peer_tls.apply_to(options, "--peer");
  options.tls_reload_interval = config.flags.server.tls_reload_interval;
  if (!config.peer_token_file.empty()) {
    std::ifstream in(config.peer_token_file, std::ios::binary);
    if (!in) throw Error(ErrorCode::kInvalidArgument, "--peer-token-file: cannot read " + config.peer_token_file);
    const std::string text{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
    // A token is one line; what editors and `echo` add around it is not part of it.
    const auto first = text.find_first_not_of(" \t\r\n");
    const auto last = text.find_last_not_of(" \t\r\n");
    if (first == std::string::npos) {
      throw Error(ErrorCode::kInvalidArgument, "--peer-token-file " + config.peer_token_file + " is empty");
    }
    options.bearer_token = text.substr(first, last - first + 1);
  }
  return options;
}

struct ModelServer::Impl {
  explicit Impl(ServerConfig c)
      : config(std::move(c)),
        ingest_secret(ingest_secret_of(config)),
        metrics(registry),
        pool(pool_threads(config.worker_threads)),
        scenes(config, pool, metrics),
        context{config, scenes, metrics, pool, ids, ingest_secret ? &*ingest_secret : nullptr},
        explore(context),
        ingest(context),
        admin(context),
        peers(peers_of(config)) {
    if (peers) {
      peer_channels = std::make_unique<rpc::ChannelPool>(peer_channel_options(config));
      handoffs = std::make_unique<HandoffSender>(context, *peers, *peer_channels);
      locator = std::make_unique<SceneLocator>(*peers, *peer_channels, metrics);
      context.peers = peers.get();
      context.handoffs = handoffs.get();
      context.locator = locator.get();
    }
  }

  void tick_loop();
  void housekeeping(Clock::time_point now);

  ServerConfig config;
  std::optional<rpc::TokenSecret> ingest_secret;
  rpc::Metrics registry;
  ServerMetrics metrics;
  ThreadPool pool;
  IdSource ids;
  SceneRegistry scenes;
  ServiceContext context;
  ExploreService explore;
  IngestService ingest;
  AdminService admin;
  std::unique_ptr<PeerRing> peers;
  std::unique_ptr<rpc::ChannelPool> peer_channels;
  std::unique_ptr<HandoffSender> handoffs;
  std::unique_ptr<SceneLocator> locator;
  std::optional<rpc::MetricsExposer> exposer;
  std::unique_ptr<rpc::ServerRunner> runner;

  std::mutex tick_mutex;
  std::condition_variable tick_cv;
  bool stopping = false;
  std::thread ticker;
  std::map<std::string, Clock::time_point> last_snapshot;
};

void ModelServer::Impl::tick_loop() {
  auto next_housekeeping = Clock::now() + kHousekeepingInterval;
  std::unique_lock lock(tick_mutex);
  while (!stopping) {
    tick_cv.wait_for(lock, kPeerInterval, [&] { return stopping; });
    if (stopping) break;
    lock.unlock();
    try {
      for (const auto& scene : scenes.all()) scene->relay().broadcast_peers();
      const auto now = Clock::now();
      if (now >= next_housekeeping) {
        housekeeping(now);
        next_housekeeping = now + kHousekeepingInterval;
      }
    } catch (const std::exception& e) {
      spdlog::error("ticker: {}", e.what());
    }
    lock.lock();
  }
}

void ModelServer::Impl::housekeeping(Clock::time_point now) {
  size_t pending = 0;
  const auto all = scenes.all();
  for (const auto& scene : all) {
    for (const auto& session : scene->sessions()) {
      if (session->retire_if_expired(now, config.session_ttl)) {
        scene->remove_session(session->id());
        continue;
      }
      pending += session->pending().size();
    }
    scene->relay().expire_requests(now, kRequestTimeout);
    if (scene->arriving() && !scene->relay().capture_active() &&
        now - scene->arrival_touched() > config.handoff_arrival_timeout) {
      scene->post([scene] {
        if (!scene->arriving() || scene->relay().capture_active() || scene->retired()) return;
        SceneState state = scene->state();
        state.arriving = false;
        scene->change_state(state);
        if (scene->storage() != nullptr) scene->storage()->sync();
        spdlog::warn("scene {}: its handoff broke off long ago; served as it is (revision {})", scene->id(),
                     state.revision);
      });
      scene->touch_arrival();  // once per timeout
    }
    if (scene->metrics().model_blocks) scene->metrics().model_blocks->Set(static_cast<double>(scene->surface_block_count()));
    if (config.snapshot_interval.count() > 0 && scene->storage() != nullptr) {
      auto [it, fresh] = last_snapshot.try_emplace(scene->id(), now);
      if (now - it->second >= config.snapshot_interval && scene->snapshot()) it->second = now;
    }
  }
  metrics.stream_set_blocks.Set(static_cast<double>(pending));
  metrics.scenes.Set(static_cast<double>(all.size()));
  scenes.expire_moved(now, config.session_ttl);
  if (locator) locator->expire(now);
}

ModelServer::ModelServer(ServerConfig config) : impl_(std::make_unique<Impl>(std::move(config))) {
  impl_->scenes.recover([this] { return impl_->ids.next(); });
}

ModelServer::~ModelServer() {
  shutdown();
  impl_->scenes.flush();
  wait_for_pool(impl_->pool);  // nothing queued may outlive the services it refers to
}

void ModelServer::start() {
  Impl& s = *impl_;
  if (!s.config.flags.metrics_listen.empty()) {
    s.exposer.emplace(s.config.flags.metrics_listen, s.registry.registry(), s.config.flags.server.announce);
  }
  s.runner = std::make_unique<rpc::ServerRunner>(s.config.flags.server, &s.registry);
  s.runner->add_service(&s.ingest, v1::Ingest::service_full_name());
  s.runner->add_service(&s.explore, v1::Explore::service_full_name());
  s.runner->add_service(&s.admin, v1::Admin::service_full_name());
  s.runner->add_drain_hook([&s] {
    // Viewers and sources reconnect (to another replica); their sessions and sequence
    // numbers carry over.
    const grpc::Status status(grpc::StatusCode::UNAVAILABLE, "server shutting down");
    s.explore.streams().finish_all(status);
    s.ingest.streams().finish_all(status);
  });
  s.runner->start();
  s.ticker = std::thread([&s] { s.tick_loop(); });
  if (s.peers) {
    s.peers->set_self(!s.config.advertise_address.empty()
                          ? s.config.advertise_address
                          : rpc::format_host_port(rpc::parse_host_port(s.config.flags.server.listen).host, port()));
    spdlog::info("handoffs: this server is {} in --peers {}", s.peers->self(), s.config.peers);
    s.handoffs->start();
  }
}

int ModelServer::port() const { return impl_->runner ? impl_->runner->port() : 0; }
int ModelServer::metrics_port() const { return impl_->exposer ? impl_->exposer->port() : 0; }

void ModelServer::shutdown() {
  Impl& s = *impl_;
  if (s.handoffs) s.handoffs->stop();  // a handoff in progress is cancelled; the copy stays
  if (s.locator) s.locator->stop();    // lookups in flight answer their viewers now
  if (s.runner) s.runner->shutdown();
  {
    std::lock_guard lock(s.tick_mutex);
    s.stopping = true;
  }
  s.tick_cv.notify_all();
  if (s.ticker.joinable()) s.ticker.join();
}

int ModelServer::run_until_signal() {
  const int signal = impl_->runner->run_until_signal();
  shutdown();
  impl_->scenes.flush();
  return signal;
}

const ServerConfig& ModelServer::config() const { return impl_->config; }
SceneRegistry& ModelServer::scenes() { return impl_->scenes; }
rpc::Metrics& ModelServer::metrics() { return impl_->registry; }

}  // namespace slamcast::model_server
