#include "slamcast/codec/mc_compact.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cstring>
#include <random>
#include <thread>

#include "codec_test_blocks.h"
#include "slamcast/codec/block_batch.h"
#include "slamcast/core/error.h"

namespace slamcast::codec {
namespace {

McBlock round_trip(const McBlock& block, size_t* bytes = nullptr) {
  std::vector<uint8_t> payload;
  encode_mc_compact(block, payload);
  if (bytes != nullptr) *bytes = payload.size();
  McBlock out;
  decode_mc_compact(payload, out);
  return out;
}

TEST(McCompact, EmptyBlockIsTheEmptyPayload) {
  std::vector<uint8_t> payload;
  encode_mc_compact(McBlock{}, payload);
  EXPECT_TRUE(payload.empty());
  McBlock out;
  out.voxels[3].mc_case = 7;
  decode_mc_compact(payload, out);
  EXPECT_EQ(out, McBlock{});
}

TEST(McCompact, AStreamOfZerosIsNotTheEmptyPayload) {
  // Found by fuzzing: the most likely decisions can code to all-zero bytes, which must not be
  // trimmed to the empty payload (that means "no surface").
  const uint8_t zeros[2] = {0, 0};
  McBlock decoded;
  decode_mc_compact(zeros, decoded);
  ASSERT_FALSE(decoded.empty());
  size_t bytes = 0;
  EXPECT_EQ(round_trip(decoded, &bytes), decoded);
  EXPECT_GE(bytes, 1u);
}

TEST(McCompact, SceneBlocksRoundTripBitExactAndSmall) {
  const test::McBlocks mc = test::scene_mc_blocks();
  size_t total = 0, surface_blocks = 0;
  for (const McBlock& b : mc.blocks) {
    size_t bytes = 0;
    const McBlock back = round_trip(b, &bytes);
    ASSERT_EQ(std::memcmp(&back, &b, sizeof(b)), 0);
    total += bytes;
    if (!b.empty()) {
      ++surface_blocks;
      EXPECT_LT(bytes, 600u);
    } else {
      EXPECT_EQ(bytes, 0u);
    }
  }
  ASSERT_GT(surface_blocks, 100u);
  // Far below the 4 bytes per surface voxel of the raw MC voxels.
  EXPECT_LT(total, surface_blocks * 400);
}

TEST(McCompact, SingleVoxelsAndCornerCases) {
  // Every case in one voxel, at every corner position of the block.
  for (int c = 1; c < 255; ++c) {
    for (int v : {0, 7, 56, 63, 448, 511, 273}) {
      McBlock b;
      b.voxels[v] = McVoxel{static_cast<uint8_t>(c), static_cast<uint8_t>(c), static_cast<uint8_t>(255 - c), 0};
      ASSERT_EQ(round_trip(b), b) << "case " << c << " voxel " << v;
    }
  }
  // Extreme colours exercise the largest residuals of every channel.
  McBlock b;
  for (int i = 0; i < kBlockVoxels; i += 2) {
    const uint8_t hi = (i / 2) % 2 ? 255 : 0;
    b.voxels[i] = McVoxel{0x0f, hi, static_cast<uint8_t>(255 - hi), hi};
  }
  // Cases 0x0f in every other voxel disagree on shared corners: stored verbatim, still exact.
  EXPECT_EQ(round_trip(b), b);
}

TEST(McCompact, RandomAndGarbageBlocksRoundTripBitExact) {
  std::mt19937 rng(11);
  for (int i = 0; i < 200; ++i) {
    const McBlock r = test::random_mc_block(rng, i % 2 ? 0.02 : 0.5);
    ASSERT_EQ(round_trip(r), r);
    const McBlock g = test::garbage_mc_block(rng);
    size_t bytes = 0;
    const McBlock back = round_trip(g, &bytes);
    ASSERT_EQ(std::memcmp(&back, &g, sizeof(g)), 0);
    EXPECT_LE(bytes, sizeof(McBlock) + 2);
  }
  // Colour on a case-0 voxel, and a stored case 255, break the conventions but survive.
  McBlock odd;
  odd.voxels[9] = McVoxel{0, 1, 2, 3};
  EXPECT_EQ(round_trip(odd), odd);
  odd.voxels[9] = McVoxel{255, 0, 0, 0};
  EXPECT_EQ(round_trip(odd), odd);
}

TEST(McCompact, DecoderRejectsTrailingBytesAndSurvivesCorruption) {
  const test::McBlocks mc = test::scene_mc_blocks();
  std::mt19937 rng(4);
  size_t checked = 0;
  for (const McBlock& b : mc.blocks) {
    if (b.empty() || ++checked > 60) continue;
    std::vector<uint8_t> payload;
    encode_mc_compact(b, payload);
    McBlock out;
    // The coder reads a few zero bytes past the end; more bytes than that are never valid.
    auto longer = payload;
    longer.insert(longer.end(), 8, 0x55);
    EXPECT_THROW(decode_mc_compact(longer, out), Error);
    for (int k = 0; k < 50; ++k) {
      auto bad = payload;
      bad[rng() % bad.size()] ^= static_cast<uint8_t>(1 + rng() % 255);
      if (rng() % 3 == 0) bad.resize(rng() % bad.size() + 1);
      try {
        decode_mc_compact(bad, out);
        // Whatever decodes keeps the MC conventions (or came from the verbatim flag).
      } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
      }
    }
  }
}

TEST(McCompact, ThreadsEncodeAndDecodeConcurrently) {
  // The coder keeps per-thread scratch state; concurrent use must not mix it up.
  const test::McBlocks mc = test::real_mc_blocks();
  std::vector<std::vector<uint8_t>> payloads(mc.blocks.size());
  for (size_t i = 0; i < mc.blocks.size(); ++i) encode_mc_compact(mc.blocks[i], payloads[i]);
  std::atomic<int> mismatches{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (size_t i = t; i < mc.blocks.size(); i += 2) {
        std::vector<uint8_t> again;
        encode_mc_compact(mc.blocks[i], again);
        McBlock back;
        decode_mc_compact(payloads[i], back);
        if (again != payloads[i] || !(back == mc.blocks[i])) ++mismatches;
      }
    });
  }
  for (std::thread& th : threads) th.join();
  EXPECT_EQ(mismatches.load(), 0);
}

TEST(McCompact, ShippedPriorsMatchTheModel) {
  // Retrain with libs/codec/tools/train_compact_priors after changing the model layout.
  EXPECT_TRUE(mc_compact_priors_match_model());
}

TEST(McCompact, TrainingCountsGiveAValidPriorsSource) {
  CompactTrainingCounts counts;
  for (const McBlock& b : test::scene_mc_blocks().blocks) count_mc_compact_decisions(b, counts);
  uint64_t decisions = 0, symbols = 0;
  for (size_t i = 0; i < counts.zeros.size(); ++i) decisions += counts.zeros[i] + counts.ones[i];
  for (uint64_t n : counts.symbols) symbols += n;
  EXPECT_GT(decisions, 10000u);
  EXPECT_GT(symbols, 10000u);
  const std::string source = mc_compact_priors_source(counts, "// test\n");
  EXPECT_NE(source.find("kCompactColourFreqs"), std::string::npos);
  EXPECT_NE(mc_compact_untrained_source().find("kCompactPriorSlots = 0"), std::string::npos);
  CompactTrainingCounts wrong;
  EXPECT_THROW(mc_compact_priors_source(wrong, ""), Error);
}

}  // namespace
}  // namespace slamcast::codec
