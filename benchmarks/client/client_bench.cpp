// Client benchmark: can one core of a viewer keep up with the stream? Measures, per core (thread
// CPU time, best of five rounds):
//   apply      ModelStore::apply of decoded 512-block batches (the decoding thread's store work)
//   mesh       ModelStore::mesh_pending on one thread (the meshing pool with one thread)
//   pipeline   decode mc-compact batches + apply + mesh, all on one thread: the whole local
//              cost of a received block when the client has a single core
//   merge      ModelStore::mesh(): the whole model as one mesh (export, rendering)
//   stream     an ExploreClient pulls the whole model from a model server in this process on
//              loopback (wall time; server, gRPC and client share the machine's cores), with
//              the adaptive request size and rate starting small
//
//   client_bench [--source synthetic|7scenes[:DIR]|batches:FILE] [--voxel M] [--frames N] [--frame-step N]
//                [--cache DIR] [--batch N] [--no-stream]

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "slamcast/bench/block_source.h"
#include "slamcast/bench/ingest_source.h"
#include "slamcast/bench/measure.h"
#include "slamcast/bench/table.h"
#include "slamcast/client/explore_client.h"
#include "slamcast/client/model_store.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/core/error.h"
#include "slamcast/mc/convert.h"
#include "slamcast/model_server/server.h"

using namespace slamcast;
using bench::best_of_five;

int main(int argc, char** argv) {
  try {
    CLI::App app("Per-core cost of a viewer's local work, and streaming a model from a local model server");
    bench::BlockSourceFlags source;
    size_t batch_blocks = 512;
    bool no_stream = false;
    source.add_to(app);
    app.add_option("--batch", batch_blocks, "Blocks per mc-compact batch")
        ->capture_default_str()
        ->check(CLI::Range(1, 1 << 22));
    app.add_flag("--no-stream", no_stream, "Skip streaming from a local model server");
    CLI11_PARSE(app, argc, argv);

    const bench::BlockModel model = source.load();
    const float vs = model.voxel_size;
    // The MC blocks with surface a server would stream, in key order (generation order differs,
    // but the per-block work does not).
    auto lookup = [&](BlockKey k) { return model.find(k); };
    std::vector<BlockKey> mc_keys;
    std::vector<McBlock> mc_blocks;
    for (BlockKey k : model.sorted_keys()) {
      McBlock b = mc::convert_block(k, lookup);
      if (b.empty()) continue;
      mc_keys.push_back(k);
      mc_blocks.push_back(b);
    }
    const size_t n = mc_keys.size();
    std::vector<std::vector<uint8_t>> batches;
    size_t payload_bytes = 0;
    for (size_t i = 0; i < n; i += batch_blocks) {
      const size_t e = std::min(n, i + batch_blocks);
      batches.push_back(codec::encode_mc_batch(codec::CodecId::kMcCompact,
                                               std::span<const BlockKey>(mc_keys.data() + i, e - i),
                                               std::span<const McBlock>(mc_blocks.data() + i, e - i)));
      payload_bytes += batches.back().size();
    }
    std::printf("model: %s, %zu MC blocks with surface, %zu batches of <= %zu blocks, %.1f B/block (mc-compact)\n",
                model.description.c_str(), n, batches.size(), batch_blocks, static_cast<double>(payload_bytes) / n);

    auto apply_all = [&](client::ModelStore& store) {
      for (size_t i = 0; i < n; i += batch_blocks) {
        const size_t e = std::min(n, i + batch_blocks);
        store.apply(std::span<const BlockKey>(mc_keys.data() + i, e - i),
                    std::span<const McBlock>(mc_blocks.data() + i, e - i), {});
      }
    };
    std::unique_ptr<client::ModelStore> store;
    const auto fresh = [&] { store = std::make_unique<client::ModelStore>(vs); };

    const double apply_s = best_of_five(fresh, [&] { apply_all(*store); });
    const double mesh_s = best_of_five(
        [&] {
          fresh();
          apply_all(*store);
        },
        [&] {
          while (store->mesh_pending(64) > 0) {
          }
        });
    const size_t triangles = store->mesh().triangle_count();
    const double pipeline_s = best_of_five(fresh, [&] {
      for (const auto& batch : batches) {
        const codec::McBatch decoded = codec::decode_mc_batch(batch);
        store->apply(decoded.keys, decoded.blocks, {});
        while (store->mesh_pending(64) > 0) {
        }
      }
    });
    const double merge_s = best_of_five([] {}, [&] { (void)store->mesh(); });

    bench::print_table_header({"step", "blocks/s per core", "us per block", "other"}, "lrrl");
    std::printf("| apply (decoded batches into the store) | %.0fk | %.2f | |\n", n / apply_s / 1e3, apply_s / n * 1e6);
    std::printf("| mesh (one meshing thread) | %.0fk | %.2f | %zu triangles, %.1f M triangles/s |\n",
                n / mesh_s / 1e3, mesh_s / n * 1e6, triangles, triangles / mesh_s / 1e6);
    std::printf("| pipeline: decode mc-compact + apply + mesh, one thread | %.0fk | %.2f | |\n", n / pipeline_s / 1e3,
                pipeline_s / n * 1e6);
    std::printf("| merge the whole model into one mesh | %.0fk | %.2f | %.1f ms |\n", n / merge_s / 1e3,
                merge_s / n * 1e6, merge_s * 1e3);
    if (no_stream) return 0;

    model_server::ServerConfig config;
    config.flags.server.listen = "127.0.0.1:0";
    config.flags.server.announce = false;
    config.flags.metrics_listen = "";
    config.snapshot_interval = std::chrono::milliseconds(0);
    model_server::ModelServer server(config);
    server.start();
    const std::string target = "127.0.0.1:" + std::to_string(server.port());
    bench::ingest_block_model(target, "bench", model);
    for (size_t threads : {size_t{1}, size_t{2}}) {
      client::ExploreOptions options;
      options.channel.target = target;
      options.scene = "bench";
      options.meshing_threads = threads;
      client::ExploreClient explorer(options);
      const auto t0 = std::chrono::steady_clock::now();
      explorer.start();
      uint32_t largest = 0;
      double fastest = 0;
      explorer.wait_until(
          [&](const client::ClientStatus& st) {
            largest = std::max(largest, st.request_blocks);
            fastest = std::max(fastest, st.request_rate_hz);
            return st.complete;
          },
          std::chrono::minutes(5));
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const client::ClientStatus st = explorer.status();
      std::printf("| stream the model from a local model server, %zu meshing thread(s) | %.0fk (wall) | %.2f | "
                  "%.2f s, %.1f MB, %.1f B/block on the wire, requests grew to %u blocks at %.0f Hz |\n",
                  threads, st.local_blocks / seconds / 1e3, seconds / st.local_blocks * 1e6, seconds,
                  st.bytes_received / 1e6, static_cast<double>(st.bytes_received) / st.local_blocks, largest, fastest);
      if (st.local_blocks != n) throw Error(ErrorCode::kInternal, "streamed model differs in size");
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "client_bench: %s\n", e.what());
    return 1;
  }
}
