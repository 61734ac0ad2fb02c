#pragma once
// Block batches: the wire format of TSDF blocks (reconstruction -> model server) and MC blocks
// (model server -> viewers), and the block codecs inside it.
//
// Batch layout (version 1, little endian):
//
//   header   20 bytes   magic "SCBB" | u8 version = 1 | u8 codec id | u8 layout | u8 flags = 0 |
//                       u32 block count | u32 key section bytes | u32 body bytes
//   keys                per block, in increasing packed-key order, its coordinates minus the
//                       previous block's (the first's minus 0, 0, 0): in the same x row
//                       (dy = dz = 0) the varint zigzag(dx) << 1, else zigzag(dx) << 1 | 1 and
//                       the varints zigzag(dy), zigzag(dz)
//   body     layout 0 (per block):   a varint payload length per block, then the payloads
//                                    concatenated, each decodable on its own (encode_*_block)
//            layout 1 (whole batch): one zstd frame of the blocks' codec bytes concatenated
//                                    (zstd codecs only; the paper's per-package compression)
//
// A batch is exactly header + keys + body bytes long. Because per-block payloads are
// self-contained, a server can encode every block version once and assemble any batch from
// the cached bytes with BatchBuilder, without re-encoding.
//
// Codecs (ids are part of the format and never reused):
//   1 tsdf-zstd          raw TsdfVoxel bytes + zstd (the paper's TSDF stream)
//   2 tsdf-shuffle-zstd  the twelve byte planes of the TsdfVoxel bytes + zstd (lossless); per
//                        block the planes of the block, in a whole batch the planes of the
//                        whole batch (byte b of every voxel of every block, blocks in key order)
//   3 mc-zstd            raw McVoxel bytes + zstd (the paper's MC stream)
//   4 mc-compact         our MC block coding, per block only (slamcast/codec/mc_compact.h)
//
// Every decoder validates everything before it allocates or writes: a wrong magic, version,
// codec, layout or flag, counts above the limits, key sections that overrun, repeat or leave
// the key range, lengths that disagree, trailing bytes, zstd frames whose content size is not
// exactly count * block size: all give Error(kInvalidArgument). Output memory is bounded by
// DecodeLimits::max_blocks blocks, whatever the input claims.

#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/voxel.h"

namespace slamcast::codec {

enum class CodecId : uint8_t {
  kTsdfZstd = 1,
  kTsdfShuffleZstd = 2,
  kMcZstd = 3,
  kMcCompact = 4,
};

enum class BatchLayout : uint8_t {
  kPerBlock = 0,
  kWholeBatch = 1,
};

enum class VoxelKind { kTsdf, kMc };

inline constexpr uint32_t kBatchMagic = 0x42424353;  // "SCBB" read as little-endian u32
inline constexpr uint8_t kBatchVersion = 1;
inline constexpr size_t kBatchHeaderBytes = 20;
inline constexpr uint32_t kDefaultMaxBlocks = 8192;

std::string_view codec_name(CodecId codec);
// "tsdf-zstd", "tsdf-shuffle-zstd", "mc-zstd", "mc-compact"; anything else is kInvalidArgument.
CodecId codec_from_name(std::string_view name);
// kInvalidArgument for an id that is not a codec.
VoxelKind voxel_kind(CodecId codec);
// Whether the codec supports BatchLayout::kWholeBatch (the zstd codecs).
bool supports_whole_batch(CodecId codec);

struct BatchHeader {
  CodecId codec = CodecId::kMcCompact;
  BatchLayout layout = BatchLayout::kPerBlock;
  uint32_t block_count = 0;
  uint32_t key_bytes = 0;
  uint32_t body_bytes = 0;
};

struct DecodeLimits {
  uint32_t max_blocks = kDefaultMaxBlocks;
};

struct EncodeOptions {
  int zstd_level = 3;
  // kWholeBatch for the zstd codecs gives the paper's package compression; mc-compact is
  // always per block.
  BatchLayout layout = BatchLayout::kPerBlock;
};

struct TsdfBatch {
  std::vector<BlockKey> keys;  // increasing
  std::vector<TsdfBlock> blocks;
};

struct McBatch {
  std::vector<BlockKey> keys;  // increasing
  std::vector<McBlock> blocks;
};

// Reads and validates the header, and that the input is exactly as long as it says.
BatchHeader read_batch_header(std::span<const uint8_t> batch, const DecodeLimits& limits = {});

// Size of the batch at the start of `data` (a recording may hold several batches back to back),
// from its header; kInvalidArgument when the header is bad or the batch is cut off.
size_t batch_extent(std::span<const uint8_t> data);

// Encodes blocks[i] under keys[i]; keys are sorted by the encoder and must be valid and
// distinct (kInvalidArgument otherwise, also for a codec of the other voxel kind).
std::vector<uint8_t> encode_tsdf_batch(CodecId codec, std::span<const BlockKey> keys, std::span<const TsdfBlock> blocks,
                                       const EncodeOptions& options = {});
std::vector<uint8_t> encode_mc_batch(CodecId codec, std::span<const BlockKey> keys, std::span<const McBlock> blocks,
                                     const EncodeOptions& options = {});

TsdfBatch decode_tsdf_batch(std::span<const uint8_t> batch, const DecodeLimits& limits = {});
McBatch decode_mc_batch(std::span<const uint8_t> batch, const DecodeLimits& limits = {});

// One block's payload for the per-block layout, appended to `out`.
void encode_tsdf_block(CodecId codec, const TsdfBlock& block, std::vector<uint8_t>& out, int zstd_level = 3);
void encode_mc_block(CodecId codec, const McBlock& block, std::vector<uint8_t>& out, int zstd_level = 3);
std::vector<uint8_t> encode_mc_block(CodecId codec, const McBlock& block, int zstd_level = 3);
// Decodes one payload (its whole span) into `out`.
void decode_tsdf_block(CodecId codec, std::span<const uint8_t> payload, TsdfBlock& out);
void decode_mc_block(CodecId codec, std::span<const uint8_t> payload, McBlock& out);

// Assembles a per-block batch from payloads made by encode_*_block with the same codec. Only
// the spans are kept until finish(): the payload bytes must stay alive until then.
class BatchBuilder {
 public:
  explicit BatchBuilder(CodecId codec);
  // kInvalidArgument for an invalid key; duplicates are reported by finish().
  void add(BlockKey key, std::span<const uint8_t> payload);
  size_t size() const { return entries_.size(); }
  void clear() { entries_.clear(); }
  // Appends the batch to `out` (cleared first) and clears the builder.
  void finish(std::vector<uint8_t>& out);
  std::vector<uint8_t> finish();

 private:
  struct Entry {
    BlockKey key;
    std::span<const uint8_t> payload;
  };
  CodecId codec_;
  std::vector<Entry> entries_;
};

}  // namespace slamcast::codec
