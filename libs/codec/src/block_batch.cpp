#include "slamcast/codec/block_batch.h"

#include <zstd.h>

#include <algorithm>
#include <cstring>
#include <memory>
#include <numeric>
#include <string>
#include <type_traits>

#include "slamcast/codec/mc_compact.h"
#include "slamcast/core/error.h"
#include "wire.h"
#include "zstd_frames.h"

namespace slamcast::codec {
namespace {

using detail::put_u16;
using detail::put_u32;
using detail::put_varint;
using detail::Reader;
using detail::zstd_append;
using detail::zstd_exact;

[[noreturn]] void invalid(const std::string& message) { throw_error(ErrorCode::kInvalidArgument, message); }

bool known_codec(uint8_t id) { return id >= 1 && id <= 4; }

size_t raw_block_bytes(CodecId codec) {
  return voxel_kind(codec) == VoxelKind::kTsdf ? sizeof(TsdfBlock) : sizeof(McBlock);
}

// Largest per-block payload a decoder accepts: a zstd frame of incompressible data, or a
// verbatim mc-compact block.
size_t max_payload_bytes(CodecId codec) {
  return codec == CodecId::kMcCompact ? sizeof(McBlock) + 16 : ZSTD_compressBound(raw_block_bytes(codec));
}

// ---------------------------------------------------------------------------------------------
// The byte planes of the TSDF voxel fields: plane b holds byte b of every voxel.
constexpr size_t kTsdfVoxelBytes = sizeof(TsdfVoxel);

void shuffle_tsdf(const TsdfBlock& block, uint8_t* out) {
  const auto* raw = reinterpret_cast<const uint8_t*>(block.voxels.data());
  for (size_t b = 0; b < kTsdfVoxelBytes; ++b) {
    uint8_t* plane = out + b * kBlockVoxels;
    for (size_t i = 0; i < kBlockVoxels; ++i) plane[i] = raw[i * kTsdfVoxelBytes + b];
  }
}

void unshuffle_tsdf(const uint8_t* in, TsdfBlock& block) {
  auto* raw = reinterpret_cast<uint8_t*>(block.voxels.data());
  for (size_t b = 0; b < kTsdfVoxelBytes; ++b) {
    const uint8_t* plane = in + b * kBlockVoxels;
    for (size_t i = 0; i < kBlockVoxels; ++i) raw[i * kTsdfVoxelBytes + b] = plane[i];
  }
}

// Codec bytes of one block before zstd (whole-batch layout and per-block zstd payloads).
void append_codec_bytes(CodecId codec, const TsdfBlock& block, std::vector<uint8_t>& out) {
  const size_t start = out.size();
  out.resize(start + sizeof(TsdfBlock));
  if (codec == CodecId::kTsdfShuffleZstd) {
    shuffle_tsdf(block, out.data() + start);
  } else {
    std::memcpy(out.data() + start, block.voxels.data(), sizeof(TsdfBlock));
  }
}

void append_codec_bytes(CodecId, const McBlock& block, std::vector<uint8_t>& out) {
  const auto* raw = reinterpret_cast<const uint8_t*>(block.voxels.data());
  out.insert(out.end(), raw, raw + sizeof(McBlock));
}

void from_codec_bytes(CodecId codec, const uint8_t* in, TsdfBlock& block) {
  if (codec == CodecId::kTsdfShuffleZstd) {
    unshuffle_tsdf(in, block);
  } else {
    std::memcpy(block.voxels.data(), in, sizeof(TsdfBlock));
  }
}

void from_codec_bytes(CodecId, const uint8_t* in, McBlock& block) {
  std::memcpy(block.voxels.data(), in, sizeof(McBlock));
}

void require_kind(CodecId codec, VoxelKind kind, const char* what) {
  if (voxel_kind(codec) != kind) {
    invalid(std::string(what) + ": codec " + std::string(codec_name(codec)) + " is for the other voxel kind");
  }
}

// ---------------------------------------------------------------------------------------------
// Header and keys.
void put_header(std::vector<uint8_t>& out, CodecId codec, BatchLayout layout, size_t count, size_t key_bytes,
                size_t body_bytes) {
  if (count > UINT32_MAX || key_bytes > UINT32_MAX || body_bytes > UINT32_MAX) invalid("batch too large");
  put_u32(out, kBatchMagic);
  out.push_back(kBatchVersion);
  out.push_back(static_cast<uint8_t>(codec));
  out.push_back(static_cast<uint8_t>(layout));
  out.push_back(0);
  put_u32(out, static_cast<uint32_t>(count));
  put_u32(out, static_cast<uint32_t>(key_bytes));
  put_u32(out, static_cast<uint32_t>(body_bytes));
}

// Keys in increasing order as coordinate deltas to the previous key.
// A key in the same x row as the previous one is one varint, zigzag(dx) << 1; any other key is
// zigzag(dx) << 1 | 1 followed by zigzag(dy) and zigzag(dz).
void put_key(std::vector<uint8_t>& out, BlockCoord& prev, BlockKey key) {
  const BlockCoord c = key.coord();
  const bool same_row = c.y == prev.y && c.z == prev.z;
  put_varint(out, detail::zigzag(c.x - prev.x) << 1 | (same_row ? 0u : 1u));
  if (!same_row) {
    put_varint(out, detail::zigzag(c.y - prev.y));
    put_varint(out, detail::zigzag(c.z - prev.z));
  }
  prev = c;
}

std::vector<BlockKey> read_keys(std::span<const uint8_t> section, uint32_t count) {
  Reader r(section, "block batch keys");
  std::vector<BlockKey> keys;
  keys.reserve(count);
  int64_t prev[3] = {0, 0, 0};
  for (uint32_t i = 0; i < count; ++i) {
    const uint32_t first = r.varint();
    prev[0] += detail::unzigzag(first >> 1);
    if ((first & 1) != 0) {
      prev[1] += detail::unzigzag(r.varint());
      prev[2] += detail::unzigzag(r.varint());
    }
    for (int64_t p : prev) {
      if (p < BlockKey::kMinCoord || p > BlockKey::kMaxCoord) r.fail("block coordinate out of range");
    }
    const BlockKey k(static_cast<int32_t>(prev[0]), static_cast<int32_t>(prev[1]), static_cast<int32_t>(prev[2]));
    if (!keys.empty() && !(keys.back() < k)) r.fail("keys not strictly increasing");
    keys.push_back(k);
  }
  if (r.remaining() != 0) r.fail("trailing bytes");
  return keys;
}

// Sorted order of the keys; invalid or repeated keys are rejected.
std::vector<uint32_t> sorted_order(std::span<const BlockKey> keys) {
  std::vector<uint32_t> order(keys.size());
  std::iota(order.begin(), order.end(), 0u);
  std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return keys[a] < keys[b]; });
  for (size_t i = 0; i < order.size(); ++i) {
    if (!keys[order[i]].valid()) invalid("block batch: invalid block key");
    if (i > 0 && keys[order[i]] == keys[order[i - 1]]) invalid("block batch: repeated block key");
  }
  return order;
}

template <class Block>
std::vector<uint8_t> encode_batch(CodecId codec, std::span<const BlockKey> keys, std::span<const Block> blocks,
                                  const EncodeOptions& options) {
  if (keys.size() != blocks.size()) invalid("block batch: key and block counts differ");
  if (options.layout == BatchLayout::kWholeBatch && !supports_whole_batch(codec)) {
    invalid("block batch: codec " + std::string(codec_name(codec)) + " has no whole-batch layout");
  }
  const std::vector<uint32_t> order = sorted_order(keys);
  std::vector<BlockKey> sorted(keys.size());
  for (size_t i = 0; i < order.size(); ++i) sorted[i] = keys[order[i]];

  if (options.layout == BatchLayout::kPerBlock) {
    std::vector<uint8_t> payloads;
    std::vector<size_t> ends;
    ends.reserve(order.size());
    for (uint32_t i : order) {
      if constexpr (std::is_same_v<Block, TsdfBlock>) {
        encode_tsdf_block(codec, blocks[i], payloads, options.zstd_level);
      } else {
        encode_mc_block(codec, blocks[i], payloads, options.zstd_level);
      }
      ends.push_back(payloads.size());
    }
    BatchBuilder builder(codec);
    for (size_t i = 0; i < order.size(); ++i) {
      const size_t begin = i == 0 ? 0 : ends[i - 1];
      builder.add(sorted[i], std::span<const uint8_t>(payloads).subspan(begin, ends[i] - begin));
    }
    return builder.finish();
  }

  std::vector<uint8_t> raw;
  raw.reserve(order.size() * sizeof(Block));
  if constexpr (std::is_same_v<Block, TsdfBlock>) {
    if (codec == CodecId::kTsdfShuffleZstd) {
      // Whole batches shuffle across blocks: plane b holds byte b of every voxel of the batch.
      raw.resize(order.size() * sizeof(TsdfBlock));
      const size_t voxels = order.size() * kBlockVoxels;
      for (size_t j = 0; j < order.size(); ++j) {
        const auto* v = reinterpret_cast<const uint8_t*>(blocks[order[j]].voxels.data());
        for (size_t b = 0; b < kTsdfVoxelBytes; ++b) {
          uint8_t* plane = raw.data() + b * voxels + j * kBlockVoxels;
          for (size_t i = 0; i < kBlockVoxels; ++i) plane[i] = v[i * kTsdfVoxelBytes + b];
        }
      }
    }
  }
  if (raw.empty()) {
    for (uint32_t i : order) append_codec_bytes(codec, blocks[i], raw);
  }
  std::vector<uint8_t> out(kBatchHeaderBytes);
  BlockCoord prev{};
  for (BlockKey k : sorted) put_key(out, prev, k);
  const size_t key_bytes = out.size() - kBatchHeaderBytes;
  if (!sorted.empty()) zstd_append(raw.data(), raw.size(), options.zstd_level, out);
  std::vector<uint8_t> header;
  put_header(header, codec, BatchLayout::kWholeBatch, sorted.size(), key_bytes,
             out.size() - kBatchHeaderBytes - key_bytes);
  std::copy(header.begin(), header.end(), out.begin());
  return out;
}

template <class Block>
void decode_batch(std::span<const uint8_t> batch, const DecodeLimits& limits, VoxelKind kind,
                  std::vector<BlockKey>& keys, std::vector<Block>& blocks) {
  const BatchHeader h = read_batch_header(batch, limits);
  require_kind(h.codec, kind, "block batch");
  const auto key_section = batch.subspan(kBatchHeaderBytes, h.key_bytes);
  const auto body = batch.subspan(kBatchHeaderBytes + h.key_bytes, h.body_bytes);
  keys = read_keys(key_section, h.block_count);
  blocks.resize(h.block_count);
  if (h.block_count == 0) return;

  if (h.layout == BatchLayout::kWholeBatch) {
    const size_t raw_bytes = raw_block_bytes(h.codec);
    std::vector<uint8_t> raw(raw_bytes * h.block_count);
    zstd_exact(body, raw.data(), raw.size(), "block batch");
    if constexpr (std::is_same_v<Block, TsdfBlock>) {
      if (h.codec == CodecId::kTsdfShuffleZstd) {
        const size_t voxels = size_t{h.block_count} * kBlockVoxels;
        for (uint32_t j = 0; j < h.block_count; ++j) {
          auto* v = reinterpret_cast<uint8_t*>(blocks[j].voxels.data());
          for (size_t b = 0; b < kTsdfVoxelBytes; ++b) {
            const uint8_t* plane = raw.data() + b * voxels + size_t{j} * kBlockVoxels;
            for (size_t i = 0; i < kBlockVoxels; ++i) v[i * kTsdfVoxelBytes + b] = plane[i];
          }
        }
        return;
      }
    }
    for (uint32_t i = 0; i < h.block_count; ++i) from_codec_bytes(h.codec, raw.data() + i * raw_bytes, blocks[i]);
    return;
  }

  Reader r(body, "block batch body");
  std::vector<uint32_t> lengths(h.block_count);
  uint64_t total = 0;
  const size_t max_payload = max_payload_bytes(h.codec);
  for (uint32_t& n : lengths) {
    n = r.varint();
    if (n > max_payload) r.fail("block payload longer than any encoder writes");
    total += n;
  }
  if (total != r.remaining()) r.fail("payload lengths disagree with the body size");
  for (uint32_t i = 0; i < h.block_count; ++i) {
    const auto payload = r.bytes(lengths[i]);
    if constexpr (std::is_same_v<Block, TsdfBlock>) {
      decode_tsdf_block(h.codec, payload, blocks[i]);
    } else {
      decode_mc_block(h.codec, payload, blocks[i]);
    }
  }
}

}  // namespace

std::string_view codec_name(CodecId codec) {
  switch (codec) {
    case CodecId::kTsdfZstd:
      return "tsdf-zstd";
    case CodecId::kTsdfShuffleZstd:
      return "tsdf-shuffle-zstd";
    case CodecId::kMcZstd:
      return "mc-zstd";
    case CodecId::kMcCompact:
      return "mc-compact";
  }
  return "unknown";
}

CodecId codec_from_name(std::string_view name) {
  for (CodecId c : {CodecId::kTsdfZstd, CodecId::kTsdfShuffleZstd, CodecId::kMcZstd, CodecId::kMcCompact}) {
    if (codec_name(c) == name) return c;
  }
  invalid("unknown block codec '" + std::string(name) + "'");
}

VoxelKind voxel_kind(CodecId codec) {
  switch (codec) {
    case CodecId::kTsdfZstd:
    case CodecId::kTsdfShuffleZstd:
      return VoxelKind::kTsdf;
    case CodecId::kMcZstd:
    case CodecId::kMcCompact:
      return VoxelKind::kMc;
  }
  invalid("unknown block codec id " + std::to_string(static_cast<int>(codec)));
}

bool supports_whole_batch(CodecId codec) {
  return codec != CodecId::kMcCompact && known_codec(static_cast<uint8_t>(codec));
}

BatchHeader read_batch_header(std::span<const uint8_t> batch, const DecodeLimits& limits) {
  Reader r(batch, "block batch header");
  if (r.u32() != kBatchMagic) r.fail("bad magic");
  if (r.u8() != kBatchVersion) r.fail("unsupported version");
  const uint8_t codec = r.u8();
  if (!known_codec(codec)) r.fail("unknown codec id");
  const uint8_t layout = r.u8();
  if (layout > 1) r.fail("unknown layout");
  if (r.u8() != 0) r.fail("unknown flags");
  BatchHeader h;
  h.codec = static_cast<CodecId>(codec);
  h.layout = static_cast<BatchLayout>(layout);
  if (h.layout == BatchLayout::kWholeBatch && !supports_whole_batch(h.codec)) r.fail("codec has no whole-batch layout");
  h.block_count = r.u32();
  h.key_bytes = r.u32();
  h.body_bytes = r.u32();
  if (h.block_count > limits.max_blocks) r.fail("more blocks than the decoder's limit");
  if (uint64_t{kBatchHeaderBytes} + h.key_bytes + h.body_bytes != batch.size()) {
    r.fail("section sizes disagree with the batch size");
  }
  // Each key takes 1 to 15 bytes; each per-block entry at least a length byte.
  if (h.key_bytes < h.block_count || h.key_bytes > 15ull * h.block_count) r.fail("key section size impossible");
  if (h.block_count == 0 && h.body_bytes != 0) r.fail("body without blocks");
  if (h.layout == BatchLayout::kPerBlock && h.body_bytes < h.block_count) r.fail("body too short for its blocks");
  return h;
}

size_t batch_extent(std::span<const uint8_t> data) {
  Reader r(data, "block batch header");
  if (r.u32() != kBatchMagic) r.fail("bad magic");
  r.bytes(8);
  const uint64_t size = uint64_t{kBatchHeaderBytes} + r.u32() + r.u32();
  if (size > data.size()) r.fail("batch cut off");
  return static_cast<size_t>(size);
}

std::vector<uint8_t> encode_tsdf_batch(CodecId codec, std::span<const BlockKey> keys, std::span<const TsdfBlock> blocks,
                                       const EncodeOptions& options) {
  require_kind(codec, VoxelKind::kTsdf, "encode_tsdf_batch");
  return encode_batch(codec, keys, blocks, options);
}

std::vector<uint8_t> encode_mc_batch(CodecId codec, std::span<const BlockKey> keys, std::span<const McBlock> blocks,
                                     const EncodeOptions& options) {
  require_kind(codec, VoxelKind::kMc, "encode_mc_batch");
  return encode_batch(codec, keys, blocks, options);
}

TsdfBatch decode_tsdf_batch(std::span<const uint8_t> batch, const DecodeLimits& limits) {
  TsdfBatch out;
  decode_batch(batch, limits, VoxelKind::kTsdf, out.keys, out.blocks);
  return out;
}

McBatch decode_mc_batch(std::span<const uint8_t> batch, const DecodeLimits& limits) {
  McBatch out;
  decode_batch(batch, limits, VoxelKind::kMc, out.keys, out.blocks);
  return out;
}

void encode_tsdf_block(CodecId codec, const TsdfBlock& block, std::vector<uint8_t>& out, int zstd_level) {
  require_kind(codec, VoxelKind::kTsdf, "encode_tsdf_block");
  thread_local std::vector<uint8_t> raw;
  raw.clear();
  append_codec_bytes(codec, block, raw);
  zstd_append(raw.data(), raw.size(), zstd_level, out);
}

void encode_mc_block(CodecId codec, const McBlock& block, std::vector<uint8_t>& out, int zstd_level) {
  require_kind(codec, VoxelKind::kMc, "encode_mc_block");
  if (codec == CodecId::kMcCompact) {
    encode_mc_compact(block, out);
  } else {
    zstd_append(reinterpret_cast<const uint8_t*>(block.voxels.data()), sizeof(McBlock), zstd_level, out);
  }
}

std::vector<uint8_t> encode_mc_block(CodecId codec, const McBlock& block, int zstd_level) {
  std::vector<uint8_t> out;
  encode_mc_block(codec, block, out, zstd_level);
  return out;
}

void decode_tsdf_block(CodecId codec, std::span<const uint8_t> payload, TsdfBlock& out) {
  require_kind(codec, VoxelKind::kTsdf, "decode_tsdf_block");
  uint8_t raw[sizeof(TsdfBlock)];
  zstd_exact(payload, raw, sizeof(raw), "tsdf block");
  from_codec_bytes(codec, raw, out);
}

void decode_mc_block(CodecId codec, std::span<const uint8_t> payload, McBlock& out) {
  require_kind(codec, VoxelKind::kMc, "decode_mc_block");
  if (codec == CodecId::kMcCompact) {
    decode_mc_compact(payload, out);
  } else {
    zstd_exact(payload, reinterpret_cast<uint8_t*>(out.voxels.data()), sizeof(McBlock), "mc block");
  }
}

BatchBuilder::BatchBuilder(CodecId codec) : codec_(codec) {
  if (!known_codec(static_cast<uint8_t>(codec))) invalid("BatchBuilder: unknown codec");
}

void BatchBuilder::add(BlockKey key, std::span<const uint8_t> payload) {
  if (!key.valid()) invalid("BatchBuilder: invalid block key");
  if (payload.size() > max_payload_bytes(codec_)) invalid("BatchBuilder: payload larger than the codec writes");
  entries_.push_back({key, payload});
}

void BatchBuilder::finish(std::vector<uint8_t>& out) {
  std::sort(entries_.begin(), entries_.end(), [](const Entry& a, const Entry& b) { return a.key < b.key; });
  for (size_t i = 1; i < entries_.size(); ++i) {
    if (entries_[i].key == entries_[i - 1].key) {
      entries_.clear();
      invalid("BatchBuilder: repeated block key");
    }
  }
  out.clear();
  out.resize(kBatchHeaderBytes);
  BlockCoord prev{};
  for (const Entry& e : entries_) put_key(out, prev, e.key);
  const size_t key_bytes = out.size() - kBatchHeaderBytes;
  for (const Entry& e : entries_) put_varint(out, static_cast<uint32_t>(e.payload.size()));
  for (const Entry& e : entries_) out.insert(out.end(), e.payload.begin(), e.payload.end());
  std::vector<uint8_t> header;
  header.reserve(kBatchHeaderBytes);
  put_header(header, codec_, BatchLayout::kPerBlock, entries_.size(), key_bytes,
             out.size() - kBatchHeaderBytes - key_bytes);
  std::copy(header.begin(), header.end(), out.begin());
  entries_.clear();
}

std::vector<uint8_t> BatchBuilder::finish() {
  std::vector<uint8_t> out;
  finish(out);
  return out;
}

}  // namespace slamcast::codec
