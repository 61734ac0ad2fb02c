// mc-compact alone: bytes, and encode/decode cost per block, per surface block and per surface
// voxel, single thread, thread CPU time (best of five rounds). Quicker than codec_bench and
// fit for a profiler:
//
//   mc_compact_bench [--source ...] [--profile-decode SECONDS] [--profile-encode SECONDS]
//
// --profile-* only repeats that step for the given thread CPU time (run it under perf record or
// perf stat) and prints the runs made.

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <iostream>
#include <vector>

#include <CLI/CLI.hpp>

#include "slamcast/bench/block_source.h"
#include "slamcast/bench/measure.h"
#include "slamcast/bench/table.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/codec/mc_compact.h"
#include "slamcast/core/error.h"
#include "slamcast/mc/convert.h"

using namespace slamcast;

namespace {

// Repeats fn for `seconds` of thread CPU time; returns the number of runs.
template <class F>
int repeat_for(double seconds, F&& fn) {
  const double start = bench::thread_cpu_seconds();
  int runs = 0;
  do {
    fn();
    ++runs;
  } while (bench::thread_cpu_seconds() - start < seconds);
  return runs;
}

// Seconds per run of fn: the best of `rounds` rounds of at least 0.1 s thread CPU time each,
// after a warm-up run (more rounds: less skew from other load on the machine).
template <class F>
double best_time(int rounds, F&& fn) {
  fn();
  double best = 1e30;
  for (int round = 0; round < rounds; ++round) {
    int runs = 0;
    const double start = bench::thread_cpu_seconds();
    do {
      fn();
      ++runs;
    } while (bench::thread_cpu_seconds() - start < 0.1);
    best = std::min(best, (bench::thread_cpu_seconds() - start) / runs);
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    CLI::App app("mc-compact bytes and per-core encode/decode cost");
    bench::BlockSourceFlags source;
    double profile_decode = 0, profile_encode = 0;
    size_t package = 512;
    int rounds = 5;
    std::string mc_file;
    source.add_to(app);
    app.add_option("--package", package, "Blocks per batch for the batch rows")->check(CLI::Range(1, 8192));
    app.add_option("--mc-batches", mc_file, "Read the MC blocks from this file of MC batches instead of --source");
    app.add_option("--rounds", rounds, "Timing rounds (the best counts)")->capture_default_str()->check(CLI::Range(1, 1000));
    app.add_option("--profile-decode", profile_decode, "Only decode payloads for this many CPU seconds");
    app.add_option("--profile-encode", profile_encode, "Only encode blocks for this many CPU seconds");
    CLI11_PARSE(app, argc, argv);

    std::vector<BlockKey> keys;
    std::vector<McBlock> mc;
    std::string description;
    if (!mc_file.empty()) {
      // MC batches back to back (codec_bench --save-mc): no fusion or conversion, quick to load
      // under valgrind.
      std::ifstream in(mc_file, std::ios::binary);
      const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      if (!in.eof() && in.fail()) throw Error(ErrorCode::kNotFound, "cannot read " + mc_file);
      for (size_t at = 0; at < bytes.size();) {
        const size_t size = codec::batch_extent(std::span(bytes).subspan(at));
        codec::McBatch batch = codec::decode_mc_batch(std::span(bytes).subspan(at, size));
        keys.insert(keys.end(), batch.keys.begin(), batch.keys.end());
        mc.insert(mc.end(), batch.blocks.begin(), batch.blocks.end());
        at += size;
      }
      description = "MC batches " + mc_file;
    } else {
      const bench::BlockModel model = source.load();
      keys = model.sorted_keys();
      auto lookup = [&](BlockKey k) { return model.find(k); };
      mc.resize(keys.size());
      for (size_t i = 0; i < keys.size(); ++i) mc[i] = mc::convert_block(keys[i], lookup);
      description = model.description;
    }
    const size_t n = mc.size();
    size_t surface_blocks = 0, surface_voxels = 0;
    for (const McBlock& b : mc) {
      surface_blocks += b.empty() ? 0 : 1;
      for (const McVoxel& v : b.voxels) surface_voxels += v.has_surface() ? 1 : 0;
    }

    std::vector<std::vector<uint8_t>> payloads(n);
    auto encode_all = [&] {
      for (size_t i = 0; i < n; ++i) {
        payloads[i].clear();
        codec::encode_mc_compact(mc[i], payloads[i]);
      }
    };
    McBlock out;
    auto decode_all = [&] {
      for (const auto& p : payloads) codec::decode_mc_compact(p, out);
    };
    encode_all();
    if (profile_encode > 0) {
      std::printf("encode runs: %d\n", repeat_for(profile_encode, encode_all));
      return 0;
    }
    if (profile_decode > 0) {
      std::printf("decode runs: %d\n", repeat_for(profile_decode, decode_all));
      return 0;
    }
    size_t bytes = 0;
    uint64_t hash = 0xcbf29ce484222325ull;  // FNV-1a of all payloads: equal hashes, equal format
    for (size_t i = 0; i < n; ++i) {
      bytes += payloads[i].size();
      for (uint8_t b : payloads[i]) hash = (hash ^ b) * 0x100000001b3ull;
      codec::decode_mc_compact(payloads[i], out);
      if (!(out == mc[i])) throw Error(ErrorCode::kInternal, "mc-compact round trip differs");
    }
    const double encode_s = best_time(rounds, encode_all);
    const double decode_s = best_time(rounds, decode_all);

    // Packages as a viewer receives them: header, keys, lengths, then the payloads.
    std::vector<std::vector<uint8_t>> batches;
    for (size_t i = 0; i < n; i += package) {
      const size_t m = std::min(package, n - i);
      batches.push_back(codec::encode_mc_batch(codec::CodecId::kMcCompact, std::span(keys).subspan(i, m),
                                               std::span(mc).subspan(i, m)));
    }
    size_t batch_bytes = 0;
    for (const auto& b : batches) batch_bytes += b.size();
    const double batch_decode_s = best_time(rounds, [&] {
      for (const auto& b : batches) codec::decode_mc_batch(b);
    });

    std::printf("source: %s, %zu blocks, %zu with surface, %zu surface voxels\n", description.c_str(), n,
                surface_blocks, surface_voxels);
    std::printf("payload bytes %zu, FNV-1a %016llx\n", bytes, static_cast<unsigned long long>(hash));
    bench::print_table_header({"step", "bytes/block", "blocks/s", "us/surface block", "ns/surface voxel"}, "lrrrr");
    auto row = [&](const char* name, size_t b, double s) {
      std::printf("| %s | %.2f | %.0fk | %.3f | %.1f |\n", name, double(b) / n, n / s / 1e3,
                  s / std::max<size_t>(1, surface_blocks) * 1e6, s / std::max<size_t>(1, surface_voxels) * 1e9);
    };
    row("encode payloads", bytes, encode_s);
    row("decode payloads", bytes, decode_s);
    row("decode batches", batch_bytes, batch_decode_s);
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "mc_compact_bench: " << e.what() << "\n";
    return 1;
  }
}
