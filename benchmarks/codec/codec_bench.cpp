// Block codec benchmark: bytes per block and per triangle, and single-thread encode/decode
// throughput, for tsdf-zstd (plain and byte-shuffled), mc-zstd, mc-compact (in packages and
// per single block) and, as the mesh a user could send instead, Draco of the same MC geometry.
//
//   codec_bench [--source synthetic|7scenes[:DIR]|batches:FILE] [--voxel M] [--package N]
//               [--frames N] [--frame-step N] [--cache DIR] [--save-tsdf FILE] [--save-mc FILE]
//
// Prints a Markdown table for docs/BENCHMARKS.md. Packages hold N blocks in key order (the
// order a sorted stream set yields, spatially coherent); "random order" rows shuffle the
// blocks first, the client's random request strategy.

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/mesh/mesh.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <random>
#include <string>
#include <tuple>
#include <vector>

#include <CLI/CLI.hpp>

#include "slamcast/bench/block_source.h"
#include "slamcast/bench/measure.h"
#include "slamcast/bench/table.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/codec/mc_compact.h"
#include "slamcast/core/error.h"
#include "slamcast/mc/convert.h"
#include "slamcast/mc/mesh.h"

using namespace slamcast;
using bench::time_per_run;
using codec::BatchLayout;
using codec::CodecId;

namespace {

struct Row {
  std::string name;
  size_t bytes = 0;
  double encode_s = 0;
  double decode_s = 0;
  bool timed = true;
};

template <class T>
std::vector<std::span<const T>> packages(const std::vector<T>& v, size_t n) {
  std::vector<std::span<const T>> out;
  for (size_t i = 0; i < v.size(); i += n) out.push_back(std::span<const T>(v).subspan(i, std::min(n, v.size() - i)));
  return out;
}

// The MC mesh of the whole model with vertices welded across blocks, as one indexed mesh.
mc::Mesh welded_mesh(const std::vector<BlockKey>& keys, const std::vector<McBlock>& blocks, float voxel_size) {
  mc::Mesh soup;
  for (size_t i = 0; i < keys.size(); ++i) mc::append_mc_block_mesh(keys[i], blocks[i], voxel_size, soup);
  mc::Mesh out;
  std::map<std::tuple<float, float, float>, uint32_t> ids;
  std::vector<uint32_t> remap(soup.vertex_count());
  for (size_t i = 0; i < soup.vertex_count(); ++i) {
    const Vec3f& p = soup.positions[i];
    auto [it, inserted] = ids.emplace(std::tuple{p.x, p.y, p.z}, static_cast<uint32_t>(out.positions.size()));
    if (inserted) {
      out.positions.push_back(p);
      out.colours.push_back(soup.colours[i]);
    }
    remap[i] = it->second;
  }
  for (uint32_t i : soup.indices) out.indices.push_back(remap[i]);
  return out;
}

std::unique_ptr<draco::Mesh> to_draco(const mc::Mesh& m) {
  auto mesh = std::make_unique<draco::Mesh>();
  const auto n = static_cast<uint32_t>(m.vertex_count());
  mesh->set_num_points(n);
  draco::GeometryAttribute pos;
  pos.Init(draco::GeometryAttribute::POSITION, nullptr, 3, draco::DT_FLOAT32, false, sizeof(float) * 3, 0);
  const int pos_id = mesh->AddAttribute(pos, true, n);
  draco::GeometryAttribute col;
  col.Init(draco::GeometryAttribute::COLOR, nullptr, 3, draco::DT_UINT8, true, 3, 0);
  const int col_id = mesh->AddAttribute(col, true, n);
  for (uint32_t i = 0; i < n; ++i) {
    mesh->attribute(pos_id)->SetAttributeValue(draco::AttributeValueIndex(i), &m.positions[i]);
    mesh->attribute(col_id)->SetAttributeValue(draco::AttributeValueIndex(i), &m.colours[i]);
  }
  mesh->SetNumFaces(m.triangle_count());
  for (size_t f = 0; f < m.triangle_count(); ++f) {
    mesh->SetFace(draco::FaceIndex(static_cast<uint32_t>(f)),
                  {draco::PointIndex(m.indices[3 * f]), draco::PointIndex(m.indices[3 * f + 1]),
                   draco::PointIndex(m.indices[3 * f + 2])});
  }
  return mesh;
}

void write_file(const std::string& path, const std::vector<uint8_t>& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::app);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}

}  // namespace

int main(int argc, char** argv) {
  try {
    CLI::App app("Bytes and single-thread throughput of the block codecs");
    bench::BlockSourceFlags source;
    size_t package = 512;
    std::string save_tsdf, save_mc;
    source.add_to(app);
    app.add_option("--package", package, "Blocks per batch")->capture_default_str()->check(CLI::Range(1, 1 << 22));
    app.add_option("--save-tsdf", save_tsdf, "Write the model as TSDF batches to FILE");
    app.add_option("--save-mc", save_mc, "Write the model's MC blocks as mc-zstd batches to FILE");
    CLI11_PARSE(app, argc, argv);

    const bench::BlockModel model = source.load();
    const std::vector<BlockKey> keys = model.sorted_keys();
    std::vector<TsdfBlock> tsdf;
    for (BlockKey k : keys) tsdf.push_back(model.tsdf.at(k));
    auto lookup = [&](BlockKey k) { return model.find(k); };
    std::vector<McBlock> mc(keys.size());
    const double convert_s = time_per_run([&] {
      for (size_t i = 0; i < keys.size(); ++i) mc[i] = mc::convert_block(keys[i], lookup);
    });
    size_t surface_blocks = 0, triangles = 0, surface_voxels = 0;
    for (const McBlock& b : mc) {
      surface_blocks += b.empty() ? 0 : 1;
      triangles += mc::mc_block_triangle_count(b);
      for (const McVoxel& v : b.voxels) surface_voxels += v.has_surface() ? 1 : 0;
    }
    const size_t n = keys.size();
    if (!save_tsdf.empty()) bench::save_block_model(model, save_tsdf);
    if (!save_mc.empty()) {
      std::filesystem::remove(save_mc);
      const auto kp = packages(keys, 4096);
      const auto bp = packages(mc, 4096);
      for (size_t i = 0; i < kp.size(); ++i) {
        write_file(save_mc, codec::encode_mc_batch(CodecId::kMcZstd, kp[i], bp[i], {3, BatchLayout::kWholeBatch}));
      }
    }

    // Random order for the request strategy that ignores space.
    std::vector<size_t> perm(n);
    for (size_t i = 0; i < n; ++i) perm[i] = i;
    std::shuffle(perm.begin(), perm.end(), std::mt19937(7));
    std::vector<BlockKey> rkeys(n);
    std::vector<McBlock> rmc(n);
    std::vector<TsdfBlock> rtsdf(n);
    for (size_t i = 0; i < n; ++i) {
      rkeys[i] = keys[perm[i]];
      rmc[i] = mc[perm[i]];
      rtsdf[i] = tsdf[perm[i]];
    }

    std::vector<Row> rows;
    auto tsdf_row = [&](const char* name, CodecId c, const std::vector<BlockKey>& k, const std::vector<TsdfBlock>& b) {
      Row r{name};
      const auto kp = packages(k, package);
      const auto bp = packages(b, package);
      std::vector<std::vector<uint8_t>> enc(kp.size());
      r.encode_s = time_per_run([&] {
        for (size_t i = 0; i < kp.size(); ++i)
          enc[i] = codec::encode_tsdf_batch(c, kp[i], bp[i], {3, BatchLayout::kWholeBatch});
      });
      for (const auto& e : enc) r.bytes += e.size();
      r.decode_s = time_per_run([&] {
        for (const auto& e : enc) codec::decode_tsdf_batch(e);
      });
      rows.push_back(r);
    };
    auto mc_row = [&](const char* name, CodecId c, BatchLayout layout, const std::vector<BlockKey>& k,
                      const std::vector<McBlock>& b) {
      Row r{name};
      const auto kp = packages(k, package);
      const auto bp = packages(b, package);
      std::vector<std::vector<uint8_t>> enc(kp.size());
      r.encode_s = time_per_run([&] {
        for (size_t i = 0; i < kp.size(); ++i) enc[i] = codec::encode_mc_batch(c, kp[i], bp[i], {3, layout});
      });
      for (const auto& e : enc) r.bytes += e.size();
      r.decode_s = time_per_run([&] {
        for (const auto& e : enc) codec::decode_mc_batch(e);
      });
      for (size_t i = 0; i < kp.size(); ++i) {
        const codec::McBatch d = codec::decode_mc_batch(enc[i]);
        for (size_t j = 0; j < d.keys.size(); ++j) {
          const size_t at = std::lower_bound(keys.begin(), keys.end(), d.keys[j]) - keys.begin();
          if (!(d.blocks[j] == mc[at])) throw Error(ErrorCode::kInternal, std::string(name) + ": round trip differs");
        }
      }
      rows.push_back(r);
    };
    tsdf_row("tsdf-zstd (paper)", CodecId::kTsdfZstd, keys, tsdf);
    tsdf_row("tsdf-shuffle-zstd", CodecId::kTsdfShuffleZstd, keys, tsdf);
    mc_row("mc-zstd (paper)", CodecId::kMcZstd, BatchLayout::kWholeBatch, keys, mc);
    mc_row("mc-zstd, random order", CodecId::kMcZstd, BatchLayout::kWholeBatch, rkeys, rmc);
    mc_row("mc-zstd, per block", CodecId::kMcZstd, BatchLayout::kPerBlock, keys, mc);
    mc_row("mc-compact", CodecId::kMcCompact, BatchLayout::kPerBlock, keys, mc);
    mc_row("mc-compact, random order", CodecId::kMcCompact, BatchLayout::kPerBlock, rkeys, rmc);

    // mc-compact, every block alone: payload bytes only, and as single-block batches.
    {
      Row alone{"mc-compact, each block alone (payload)"};
      Row single{"mc-compact, single-block batches"};
      std::vector<std::vector<uint8_t>> payloads(n);
      alone.encode_s = time_per_run([&] {
        for (size_t i = 0; i < n; ++i) {
          payloads[i].clear();
          codec::encode_mc_compact(mc[i], payloads[i]);
        }
      });
      McBlock out;
      alone.decode_s = time_per_run([&] {
        for (const auto& p : payloads) codec::decode_mc_compact(p, out);
      });
      for (size_t i = 0; i < n; ++i) {
        alone.bytes += payloads[i].size();
        single.bytes +=
            codec::encode_mc_batch(CodecId::kMcCompact, std::span(keys).subspan(i, 1), std::span(mc).subspan(i, 1))
                .size();
      }
      single.timed = false;
      rows.push_back(alone);
      rows.push_back(single);

      // Assembling packages from cached payloads (the model server's compress-once path).
      codec::BatchBuilder builder(CodecId::kMcCompact);
      std::vector<uint8_t> batch;
      const double assemble_s = time_per_run([&] {
        for (size_t i = 0; i < n; i += package) {
          for (size_t j = i; j < std::min(n, i + package); ++j) builder.add(keys[j], payloads[j]);
          builder.finish(batch);
        }
      });
      std::printf("batch assembly from cached payloads: %.0f ns per block\n", assemble_s / n * 1e9);
    }

    // Draco of the welded MC mesh.
    const mc::Mesh welded = welded_mesh(keys, mc, model.voxel_size);
    const auto dmesh = to_draco(welded);
    Vec3f lo{1e9f, 1e9f, 1e9f}, hi{-1e9f, -1e9f, -1e9f};
    for (const Vec3f& p : welded.positions) {
      lo = cwise_min(lo, p);
      hi = cwise_max(hi, p);
    }
    const float extent = std::max({hi.x - lo.x, hi.y - lo.y, hi.z - lo.z});
    const int bits = static_cast<int>(std::ceil(std::log2(extent / (model.voxel_size / 4) + 1)));
    for (int speed : {0, 5}) {
      Row r{"Draco mesh, speed " + std::to_string(speed) + ", " + std::to_string(bits) + "-bit positions"};
      draco::Encoder enc;
      enc.SetSpeedOptions(speed, speed);
      enc.SetAttributeQuantization(draco::GeometryAttribute::POSITION, bits);
      draco::EncoderBuffer buf;
      r.encode_s = time_per_run(
          [&] {
            buf.Clear();
            if (!enc.EncodeMeshToBuffer(*dmesh, &buf).ok()) throw Error(ErrorCode::kInternal, "draco encode failed");
          },
          0.2);
      r.bytes = buf.size();
      r.decode_s = time_per_run(
          [&] {
            draco::DecoderBuffer in;
            in.Init(buf.data(), buf.size());
            draco::Decoder dec;
            if (!dec.DecodeMeshFromBuffer(&in).ok()) throw Error(ErrorCode::kInternal, "draco decode failed");
          },
          0.2);
      rows.push_back(r);
    }

    std::printf("\nsource: %s, voxel %.1f mm, packages of %zu blocks\n", model.description.c_str(),
                model.voxel_size * 1000, package);
    std::printf(
        "blocks %zu, with surface %zu (%.0f%%), surface voxels %zu, triangles %zu (welded mesh: %zu vertices)\n", n,
        surface_blocks, 100.0 * surface_blocks / n, surface_voxels, triangles, welded.vertex_count());
    std::printf("TSDF->MC conversion: %.0f blocks/s (one thread)\n\n", n / convert_s);
    bench::print_table_header({"codec", "bytes/block", "bytes/surface block", "bytes/triangle", "vs mc-zstd",
                               "encode blocks/s", "decode blocks/s"},
                              "lrrrrrr");
    const double mc_zstd = static_cast<double>(rows[2].bytes);
    for (const Row& r : rows) {
      std::printf("| %s | %.1f | %.1f | %.2f | %.2f |", r.name.c_str(), double(r.bytes) / n,
                  double(r.bytes) / std::max<size_t>(1, surface_blocks),
                  double(r.bytes) / std::max<size_t>(1, triangles), r.bytes / mc_zstd);
      if (r.timed) {
        std::printf(" %.0fk | %.0fk |\n", n / r.encode_s / 1e3, n / r.decode_s / 1e3);
      } else {
        std::printf(" | |\n");
      }
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "codec_bench: " << e.what() << "\n";
    return 1;
  }
}
