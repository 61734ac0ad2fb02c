#include "slamcast/codec/block_batch.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <map>
#include <random>

#include "codec_test_blocks.h"
#include "slamcast/core/error.h"

namespace slamcast::codec {
namespace {

constexpr CodecId kTsdfCodecs[] = {CodecId::kTsdfZstd, CodecId::kTsdfShuffleZstd};
constexpr CodecId kMcCodecs[] = {CodecId::kMcZstd, CodecId::kMcCompact};

std::vector<BatchLayout> layouts(CodecId c) {
  if (supports_whole_batch(c)) return {BatchLayout::kPerBlock, BatchLayout::kWholeBatch};
  return {BatchLayout::kPerBlock};
}

// Expected decode result: the input sorted by key.
template <class Block>
std::map<BlockKey, Block> by_key(const std::vector<BlockKey>& keys, const std::vector<Block>& blocks) {
  std::map<BlockKey, Block> m;
  for (size_t i = 0; i < keys.size(); ++i) m[keys[i]] = blocks[i];
  return m;
}

template <class Block>
void expect_bit_exact(const std::map<BlockKey, Block>& want, const std::vector<BlockKey>& keys,
                      const std::vector<Block>& blocks) {
  ASSERT_EQ(keys.size(), want.size());
  ASSERT_EQ(blocks.size(), want.size());
  size_t i = 0;
  for (const auto& [key, block] : want) {
    ASSERT_EQ(keys[i], key);
    ASSERT_EQ(std::memcmp(&blocks[i], &block, sizeof(Block)), 0) << "block " << i;
    ++i;
  }
}

TEST(BlockBatch, CodecNamesRoundTrip) {
  for (CodecId c : {CodecId::kTsdfZstd, CodecId::kTsdfShuffleZstd, CodecId::kMcZstd, CodecId::kMcCompact}) {
    EXPECT_EQ(codec_from_name(codec_name(c)), c);
  }
  EXPECT_EQ(codec_name(CodecId::kMcCompact), "mc-compact");
  EXPECT_THROW(codec_from_name("mc-lzma"), Error);
  EXPECT_THROW(voxel_kind(static_cast<CodecId>(9)), Error);
  EXPECT_FALSE(supports_whole_batch(CodecId::kMcCompact));
  EXPECT_TRUE(supports_whole_batch(CodecId::kTsdfShuffleZstd));
}

TEST(BlockBatch, RandomTsdfBlocksRoundTripBitExactInEveryCodecAndLayout) {
  std::mt19937 rng(3);
  const std::vector<BlockKey> keys = test::random_keys(rng, 40);
  std::vector<TsdfBlock> blocks;
  for (size_t i = 0; i < keys.size(); ++i) blocks.push_back(test::random_tsdf_block(rng));
  const auto want = by_key(keys, blocks);
  for (CodecId c : kTsdfCodecs) {
    for (BatchLayout layout : layouts(c)) {
      const auto bytes = encode_tsdf_batch(c, keys, blocks, {3, layout});
      const BatchHeader h = read_batch_header(bytes);
      EXPECT_EQ(h.codec, c);
      EXPECT_EQ(h.layout, layout);
      EXPECT_EQ(h.block_count, keys.size());
      const TsdfBatch got = decode_tsdf_batch(bytes);
      expect_bit_exact(want, got.keys, got.blocks);
    }
  }
}

TEST(BlockBatch, SceneBlocksRoundTripAndCompress) {
  const test::TsdfBlocks tsdf = test::scene_tsdf_blocks();
  const test::McBlocks mc = test::scene_mc_blocks();
  ASSERT_GT(tsdf.keys.size(), 300u);
  const auto want_tsdf = by_key(tsdf.keys, tsdf.blocks);
  const auto want_mc = by_key(mc.keys, mc.blocks);
  for (CodecId c : kTsdfCodecs) {
    for (BatchLayout layout : layouts(c)) {
      const auto bytes = encode_tsdf_batch(c, tsdf.keys, tsdf.blocks, {3, layout});
      EXPECT_LT(bytes.size(), tsdf.keys.size() * sizeof(TsdfBlock) / 2) << codec_name(c);
      const TsdfBatch got = decode_tsdf_batch(bytes);
      expect_bit_exact(want_tsdf, got.keys, got.blocks);
    }
  }
  size_t mc_zstd_bytes = 0;
  for (CodecId c : kMcCodecs) {
    for (BatchLayout layout : layouts(c)) {
      const auto bytes = encode_mc_batch(c, mc.keys, mc.blocks, {3, layout});
      const McBatch got = decode_mc_batch(bytes);
      expect_bit_exact(want_mc, got.keys, got.blocks);
      if (c == CodecId::kMcZstd && layout == BatchLayout::kWholeBatch) mc_zstd_bytes = bytes.size();
      if (c == CodecId::kMcCompact) {
        EXPECT_LT(bytes.size(), mc_zstd_bytes);
      }
    }
  }
}

TEST(BlockBatch, RealBlocksRoundTripInEveryCodecAndLayout) {
  const test::TsdfBlocks tsdf = test::real_tsdf_blocks();
  ASSERT_EQ(tsdf.keys.size(), 27u);
  const auto want_tsdf = by_key(tsdf.keys, tsdf.blocks);
  for (CodecId c : kTsdfCodecs) {
    for (BatchLayout layout : layouts(c)) {
      const TsdfBatch got = decode_tsdf_batch(encode_tsdf_batch(c, tsdf.keys, tsdf.blocks, {3, layout}));
      expect_bit_exact(want_tsdf, got.keys, got.blocks);
    }
  }
  const test::McBlocks mc = test::real_mc_blocks();
  ASSERT_EQ(mc.keys.size(), 256u);
  const auto want_mc = by_key(mc.keys, mc.blocks);
  std::map<CodecId, size_t> bytes;
  for (CodecId c : kMcCodecs) {
    for (BatchLayout layout : layouts(c)) {
      const auto encoded = encode_mc_batch(c, mc.keys, mc.blocks, {3, layout});
      const McBatch got = decode_mc_batch(encoded);
      expect_bit_exact(want_mc, got.keys, got.blocks);
      bytes[c] = encoded.size();
    }
  }
  // mc-compact's priors were trained on such blocks: it must beat zstd clearly on them.
  EXPECT_LT(2 * bytes[CodecId::kMcCompact], bytes[CodecId::kMcZstd]);
}

TEST(BlockBatch, EmptyBatchesAndEmptyBlocks) {
  for (CodecId c : kMcCodecs) {
    for (BatchLayout layout : layouts(c)) {
      const auto bytes = encode_mc_batch(c, {}, {}, {3, layout});
      EXPECT_EQ(bytes.size(), kBatchHeaderBytes);
      EXPECT_TRUE(decode_mc_batch(bytes).keys.empty());
    }
  }
  // An empty MC block costs its key and a zero length in mc-compact.
  const std::vector<BlockKey> keys{BlockKey(1, 2, 3)};
  const std::vector<McBlock> blocks(1);
  const auto bytes = encode_mc_batch(CodecId::kMcCompact, keys, blocks);
  EXPECT_EQ(bytes.size(), kBatchHeaderBytes + 3 + 1);  // key (flag, dy, dz) and a zero length
  EXPECT_EQ(decode_mc_batch(bytes).blocks[0], McBlock{});
}

TEST(BlockBatch, EncoderRejectsBadInput) {
  const std::vector<BlockKey> two{BlockKey(1, 1, 1), BlockKey(1, 1, 1)};
  const std::vector<McBlock> blocks(2);
  EXPECT_THROW(encode_mc_batch(CodecId::kMcZstd, two, blocks), Error);  // repeated key
  const std::vector<BlockKey> bad{BlockKey(1, 1, 1), BlockKey::invalid()};
  EXPECT_THROW(encode_mc_batch(CodecId::kMcZstd, bad, blocks), Error);
  EXPECT_THROW(encode_mc_batch(CodecId::kMcZstd, std::vector<BlockKey>{BlockKey(0, 0, 0)}, blocks), Error);
  EXPECT_THROW(encode_mc_batch(CodecId::kTsdfZstd, {}, {}), Error);  // wrong voxel kind
  EXPECT_THROW(encode_mc_batch(CodecId::kMcCompact, {}, {}, {3, BatchLayout::kWholeBatch}), Error);
  EXPECT_THROW(encode_tsdf_batch(CodecId::kMcZstd, {}, {}), Error);
  const auto mc = encode_mc_batch(CodecId::kMcZstd, {}, {});
  EXPECT_THROW(decode_tsdf_batch(mc), Error);  // an MC batch is not a TSDF batch
}

TEST(BlockBatch, BuilderAssemblesCachedPayloadsIntoTheSameBatch) {
  const test::McBlocks mc = test::scene_mc_blocks();
  for (CodecId c : kMcCodecs) {
    // Payloads encoded once, in arbitrary order, reused for two different batches.
    std::vector<std::vector<uint8_t>> payloads;
    for (const McBlock& b : mc.blocks) payloads.push_back(encode_mc_block(c, b));
    BatchBuilder builder(c);
    for (size_t i = mc.keys.size(); i-- > 0;) builder.add(mc.keys[i], payloads[i]);
    EXPECT_EQ(builder.size(), mc.keys.size());
    const auto assembled = builder.finish();
    EXPECT_EQ(builder.size(), 0u);
    EXPECT_EQ(assembled, encode_mc_batch(c, mc.keys, mc.blocks));
    const McBatch got = decode_mc_batch(assembled);
    expect_bit_exact(by_key(mc.keys, mc.blocks), got.keys, got.blocks);

    builder.add(mc.keys[5], payloads[5]);
    builder.add(mc.keys[2], payloads[2]);
    const McBatch two = decode_mc_batch(builder.finish());
    ASSERT_EQ(two.keys.size(), 2u);
    EXPECT_EQ(two.blocks[two.keys[0] == mc.keys[2] ? 0 : 1], mc.blocks[2]);

    builder.add(mc.keys[1], payloads[1]);
    builder.add(mc.keys[1], payloads[1]);
    EXPECT_THROW(builder.finish(), Error);
    EXPECT_EQ(builder.size(), 0u);
    EXPECT_THROW(builder.add(BlockKey::invalid(), payloads[0]), Error);
  }
}

TEST(BlockBatch, PerBlockPayloadsDecodeAlone) {
  std::mt19937 rng(8);
  const TsdfBlock t = test::random_tsdf_block(rng);
  for (CodecId c : kTsdfCodecs) {
    std::vector<uint8_t> payload;
    encode_tsdf_block(c, t, payload);
    TsdfBlock back;
    decode_tsdf_block(c, payload, back);
    EXPECT_EQ(std::memcmp(&back, &t, sizeof(t)), 0);
    payload.push_back(0);
    EXPECT_THROW(decode_tsdf_block(c, payload, back), Error);  // trailing byte after the frame
  }
  const McBlock m = test::random_mc_block(rng, 0.3);
  for (CodecId c : kMcCodecs) {
    McBlock back;
    decode_mc_block(c, encode_mc_block(c, m), back);
    EXPECT_EQ(back, m);
  }
  McBlock back;
  EXPECT_THROW(decode_mc_block(CodecId::kTsdfZstd, {}, back), Error);
}

TEST(BlockBatch, BatchExtentSplitsRecordings) {
  const test::McBlocks mc = test::scene_mc_blocks();
  std::vector<uint8_t> recording;
  const auto a = encode_mc_batch(CodecId::kMcCompact, std::span(mc.keys).first(10), std::span(mc.blocks).first(10));
  const auto b = encode_mc_batch(CodecId::kMcZstd, std::span(mc.keys).first(3), std::span(mc.blocks).first(3),
                                 {3, BatchLayout::kWholeBatch});
  recording.insert(recording.end(), a.begin(), a.end());
  recording.insert(recording.end(), b.begin(), b.end());
  const std::span<const uint8_t> all(recording);
  EXPECT_EQ(batch_extent(all), a.size());
  EXPECT_EQ(batch_extent(all.subspan(a.size())), b.size());
  EXPECT_THROW(batch_extent(all.subspan(a.size()).first(b.size() - 1)), Error);
  EXPECT_THROW(batch_extent(all.first(7)), Error);
}

// Every way of breaking a batch gives kInvalidArgument, never a crash or an oversized buffer.
class Corruption : public ::testing::Test {
 protected:
  static void expect_invalid(const std::vector<uint8_t>& bytes, const DecodeLimits& limits = {}) {
    try {
      decode_mc_batch(bytes, limits);
      ADD_FAILURE() << "decoded a corrupt batch";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << e.what();
    }
  }
  static void set_u32(std::vector<uint8_t>& b, size_t offset, uint32_t v) { std::memcpy(b.data() + offset, &v, 4); }
  static uint32_t get_u32(const std::vector<uint8_t>& b, size_t offset) {
    uint32_t v;
    std::memcpy(&v, b.data() + offset, 4);
    return v;
  }
};

TEST_F(Corruption, HeaderFields) {
  const test::McBlocks mc = test::scene_mc_blocks();
  const auto good = encode_mc_batch(CodecId::kMcCompact, mc.keys, mc.blocks);
  ASSERT_NO_THROW(decode_mc_batch(good));
  for (size_t offset : {0, 4, 5, 6, 7}) {
    auto b = good;
    b[offset] ^= 0x40;
    expect_invalid(b);
  }
  auto b = good;
  b[5] = static_cast<uint8_t>(CodecId::kTsdfZstd);  // a TSDF codec in an MC batch
  expect_invalid(b);
  b = good;
  b[6] = 1;  // whole-batch layout for mc-compact
  expect_invalid(b);
  for (uint32_t count : {0u, get_u32(good, 8) - 1, get_u32(good, 8) + 1, 0xFFFFFFFFu}) {
    b = good;
    set_u32(b, 8, count);
    expect_invalid(b);
  }
  b = good;
  set_u32(b, 12, get_u32(good, 12) + 1);
  expect_invalid(b);
  b = good;
  b.push_back(0);
  expect_invalid(b);
  b = good;
  b.pop_back();
  expect_invalid(b);
  expect_invalid(std::vector<uint8_t>(good.begin(), good.begin() + 19));
  expect_invalid({});
  expect_invalid(good, DecodeLimits{static_cast<uint32_t>(mc.keys.size() - 1)});
}

TEST_F(Corruption, KeysAndLengths) {
  const std::vector<BlockKey> keys{BlockKey(0, 0, 0), BlockKey(1, 0, 0)};
  const std::vector<McBlock> blocks(2);
  const auto good = encode_mc_batch(CodecId::kMcCompact, keys, blocks);
  // Layout: header, keys [0] (same row, dx 0) and [4] (same row, dx 1), then lengths 0, 0.
  ASSERT_EQ(good.size(), kBatchHeaderBytes + 2 + 2);
  EXPECT_EQ(good[kBatchHeaderBytes + 1], 4);
  auto b = good;
  b[kBatchHeaderBytes + 1] = 0;  // second key equals the first
  expect_invalid(b);
  b = good;
  b[kBatchHeaderBytes + 0] = 8;  // first key (2, 0, 0), second (1, 0, 0): not increasing
  b[kBatchHeaderBytes + 1] = 2;
  expect_invalid(b);
  b = good;
  b[kBatchHeaderBytes + 2] = 1;  // a payload length with no payload bytes
  expect_invalid(b);
  b = good;
  b[kBatchHeaderBytes + 0] = 0x80;  // an unterminated varint runs past the key section
  expect_invalid(b);
  b = good;
  b[kBatchHeaderBytes + 1] = 5;  // a row change whose dy, dz are missing
  expect_invalid(b);

  // A coordinate beyond the key range.
  std::vector<uint8_t> far(good.begin(), good.begin() + kBatchHeaderBytes);
  set_u32(far, 8, 1);
  const uint8_t key[] = {0x80, 0x80, 0x80, 0x04};  // zigzag(2^21) << 1: dx = 2^21
  far.insert(far.end(), key, key + 4);
  far.push_back(0);
  set_u32(far, 12, 4);
  set_u32(far, 16, 1);
  expect_invalid(far);
}

TEST_F(Corruption, ZstdBodiesAreBoundedByTheBlockCount) {
  const test::McBlocks mc = test::scene_mc_blocks();
  const auto keys = std::span(mc.keys).first(4);
  const auto blocks = std::span(mc.blocks).first(4);
  const auto good = encode_mc_batch(CodecId::kMcZstd, keys, blocks, {3, BatchLayout::kWholeBatch});
  ASSERT_NO_THROW(decode_mc_batch(good));

  // A frame that claims (and holds) more content than the header's blocks.
  std::vector<uint8_t> b(good.begin(), good.begin() + kBatchHeaderBytes + get_u32(good, 12));
  const auto other = encode_mc_batch(CodecId::kMcZstd, std::span(mc.keys).first(10), std::span(mc.blocks).first(10),
                                     {3, BatchLayout::kWholeBatch});
  const size_t other_body = kBatchHeaderBytes + get_u32(other, 12);
  b.insert(b.end(), other.begin() + other_body, other.end());
  set_u32(b, 16, static_cast<uint32_t>(other.size() - other_body));
  expect_invalid(b);

  // Flipping bytes inside the frame: the decoder may fail or not, but only as Error.
  for (size_t i = kBatchHeaderBytes + get_u32(good, 12); i < good.size(); ++i) {
    auto c = good;
    c[i] ^= 0x5A;
    try {
      decode_mc_batch(c);
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    }
  }
}

}  // namespace
}  // namespace slamcast::codec
