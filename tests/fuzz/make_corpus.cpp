// Writes the seed corpus of the fuzz targets into tests/fuzz/corpus/<target>/seed-*: valid
// inputs of every codec and layout made from the real blocks of tests/unit/codec/data, so the
// fuzzers start deep inside the decoders. Regression inputs (crashes found and fixed) live
// beside them as regress-*; never delete those.
//
//   fuzz_make_corpus tests/fuzz/corpus

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <span>
#include <vector>

#include "codec_test_blocks.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/codec/frame_codec.h"
#include "slamcast/codec/mc_compact.h"

using namespace slamcast;
using namespace slamcast::codec;

namespace {

void write(const std::filesystem::path& path, std::span<const uint8_t> bytes) {
  std::filesystem::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  std::cout << path.string() << " " << bytes.size() << " bytes\n";
}

std::vector<uint8_t> with_selector(uint8_t selector, const std::vector<uint8_t>& payload) {
  std::vector<uint8_t> out(payload.size() + 1, selector);
  std::copy(payload.begin(), payload.end(), out.begin() + 1);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: fuzz_make_corpus CORPUS_DIR\n";
    return 2;
  }
  const std::filesystem::path dir = argv[1];
  const test::McBlocks mc = test::real_mc_blocks();
  const test::TsdfBlocks tsdf = test::real_tsdf_blocks();
  const auto mk = std::span(mc.keys), tk = std::span(tsdf.keys);
  const auto mb = std::span(mc.blocks);
  const auto tb = std::span(tsdf.blocks);

  const auto batches = dir / "block_batch";
  write(batches / "seed-mc-compact-8", encode_mc_batch(CodecId::kMcCompact, mk.first(8), mb.first(8)));
  write(batches / "seed-mc-zstd-whole-4",
        encode_mc_batch(CodecId::kMcZstd, mk.subspan(8, 4), mb.subspan(8, 4), {3, BatchLayout::kWholeBatch}));
  write(batches / "seed-mc-zstd-per-block-2", encode_mc_batch(CodecId::kMcZstd, mk.subspan(12, 2), mb.subspan(12, 2)));
  write(batches / "seed-tsdf-zstd-whole-1",
        encode_tsdf_batch(CodecId::kTsdfZstd, tk.first(1), tb.first(1), {3, BatchLayout::kWholeBatch}));
  write(batches / "seed-tsdf-shuffle-per-block-2",
        encode_tsdf_batch(CodecId::kTsdfShuffleZstd, tk.subspan(4, 2), tb.subspan(4, 2)));
  const std::vector<McBlock> empties(3);
  const std::vector<BlockKey> far{BlockKey(BlockKey::kMinCoord, 0, 5), BlockKey(0, BlockKey::kMaxCoord, -1),
                                  BlockKey(7, 7, 7)};
  write(batches / "seed-mc-compact-empty-blocks-3", encode_mc_batch(CodecId::kMcCompact, far, empties));
  write(batches / "seed-mc-zstd-no-blocks", encode_mc_batch(CodecId::kMcZstd, {}, {}, {3, BatchLayout::kWholeBatch}));

  const auto compact = dir / "mc_compact";
  for (size_t i : {0, 17, 50, 99, 150, 201, 255}) {
    std::vector<uint8_t> payload;
    encode_mc_compact(mc.blocks[i], payload);
    write(compact / ("seed-real-" + std::to_string(i)), payload);
  }
  McBlock odd = mc.blocks[3];
  odd.voxels[0] = McVoxel{255, 1, 2, 3};  // breaks the conventions: stored verbatim
  std::vector<uint8_t> verbatim;
  encode_mc_compact(odd, verbatim);
  write(compact / "seed-verbatim", verbatim);
  write(compact / "seed-raw-block",
        std::span(reinterpret_cast<const uint8_t*>(mc.blocks[40].voxels.data()), sizeof(McBlock)));

  const auto frames = dir / "frame_codec";
  DepthImage depth{32, 24, std::vector<uint16_t>(32 * 24)};
  ColourImage colour{32, 24, std::vector<uint8_t>(32 * 24 * 3)};
  for (size_t i = 0; i < depth.pixels.size(); ++i) {
    depth.pixels[i] = static_cast<uint16_t>(1000 + 7 * (i % 32) + 3 * (i / 32));
    for (int c = 0; c < 3; ++c) colour.rgb[3 * i + c] = static_cast<uint8_t>(i * (c + 1));
  }
  write(frames / "seed-depth-png16", with_selector(0, encode_depth(depth, DepthCodec::kPng16)));
  write(frames / "seed-depth-zstd", with_selector(1, encode_depth(depth, DepthCodec::kZstd)));
  write(frames / "seed-colour-jpeg", with_selector(2, encode_colour(colour, ColourCodec::kJpeg)));
  ColourImage small{8, 8, std::vector<uint8_t>(8 * 8 * 3, 77)};
  write(frames / "seed-colour-raw", with_selector(3, encode_colour(small, ColourCodec::kRaw)));
  return 0;
}
