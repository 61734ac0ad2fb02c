#include "codec_test_blocks.h"

#include <algorithm>
#include <fstream>
#include <iterator>
#include <set>

#include "slamcast/codec/block_batch.h"
#include "slamcast/mc/convert.h"
#include "slamcast/mc/sdf_sampler.h"

namespace slamcast::codec::test {

std::vector<BlockKey> random_keys(std::mt19937& rng, size_t n) {
  std::uniform_int_distribution<int32_t> any(BlockKey::kMinCoord, BlockKey::kMaxCoord);
  std::uniform_int_distribution<int32_t> near(-40, 40);
  std::set<BlockKey> keys;
  keys.insert(BlockKey(BlockKey::kMinCoord, BlockKey::kMinCoord, BlockKey::kMinCoord));
  keys.insert(BlockKey(BlockKey::kMaxCoord, BlockKey::kMaxCoord, BlockKey::kMaxCoord));
  while (keys.size() < n) {
    keys.insert(rng() % 4 == 0 ? BlockKey(any(rng), any(rng), any(rng)) : BlockKey(near(rng), near(rng), near(rng)));
  }
  std::vector<BlockKey> out(keys.begin(), keys.end());
  out.resize(n);
  std::shuffle(out.begin(), out.end(), rng);
  return out;
}

TsdfBlock random_tsdf_block(std::mt19937& rng) {
  TsdfBlock b;
  auto* raw = reinterpret_cast<uint8_t*>(b.voxels.data());
  for (size_t i = 0; i < sizeof(TsdfBlock); ++i) raw[i] = static_cast<uint8_t>(rng());
  return b;
}

McBlock random_mc_block(std::mt19937& rng, double surface_fraction) {
  std::bernoulli_distribution surface(surface_fraction);
  McBlock b;
  for (McVoxel& v : b.voxels) {
    if (!surface(rng)) continue;
    v = McVoxel{static_cast<uint8_t>(1 + rng() % 254), static_cast<uint8_t>(rng()), static_cast<uint8_t>(rng()),
                static_cast<uint8_t>(rng())};
  }
  return b;
}

McBlock garbage_mc_block(std::mt19937& rng) {
  McBlock b;
  auto* raw = reinterpret_cast<uint8_t*>(b.voxels.data());
  for (size_t i = 0; i < sizeof(McBlock); ++i) raw[i] = static_cast<uint8_t>(rng());
  return b;
}

namespace {

const mc::TsdfBlockMap& scene() {
  static const mc::TsdfBlockMap map = [] {
    mc::SdfScene s;
    s.add_sphere({0.03f, 0.0f, 0.05f}, 0.08f, {200, 120, 40});
    s.add_box({-0.06f, 0.05f, -0.03f}, {0.05f, 0.03f, 0.06f}, {40, 90, 220});
    s.add_plane({0.1f, 0.05f, 1.0f}, -0.1f, {180, 180, 170});
    mc::SdfSampling sampling;
    sampling.voxel_size = 0.005f;
    sampling.min = {-0.2f, -0.2f, -0.2f};
    sampling.max = {0.2f, 0.2f, 0.2f};
    return mc::sample_sdf_blocks(s, sampling);
  }();
  return map;
}

}  // namespace

TsdfBlocks scene_tsdf_blocks() {
  TsdfBlocks out;
  for (const auto& [key, block] : scene()) {
    out.keys.push_back(key);
    out.blocks.push_back(block);
  }
  return out;
}

McBlocks scene_mc_blocks() {
  McBlocks out;
  const mc::TsdfBlockMap& map = scene();
  auto lookup = [&](BlockKey k) -> const TsdfBlock* {
    auto it = map.find(k);
    return it == map.end() ? nullptr : &it->second;
  };
  for (const auto& [key, block] : map) {
    out.keys.push_back(key);
    out.blocks.push_back(mc::convert_block(key, lookup));
  }
  return out;
}

namespace {

std::vector<uint8_t> read_data(const char* name) {
  const std::string path = std::string(SLAMCAST_SOURCE_DIR) + "/tests/unit/codec/data/" + name;
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("missing test data " + path);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

}  // namespace

TsdfBlocks real_tsdf_blocks() {
  TsdfBatch b = decode_tsdf_batch(read_data("7scenes-tsdf-27.scbb"));
  return {std::move(b.keys), std::move(b.blocks)};
}

McBlocks real_mc_blocks() {
  McBatch b = decode_mc_batch(read_data("7scenes-mc-256.scbb"));
  return {std::move(b.keys), std::move(b.blocks)};
}

}  // namespace slamcast::codec::test
