#pragma once
// One version of one MC block as the scene publishes it: immutable once published and shared
// (std::shared_ptr) by every request that sends it, with its payloads encoded once.

#include <array>
#include <cstdint>
#include <memory>
#include <mutex>
#include <span>
#include <vector>

#include "slamcast/codec/block_batch.h"
#include "slamcast/core/block_key.h"
#include "slamcast/core/voxel.h"

namespace slamcast::model_server {

// The MC codecs a session can choose; index of McRecord's payload per codec.
inline constexpr size_t kMcCodecCount = 2;
size_t mc_codec_index(codec::CodecId codec);  // kMcCompact 0, kMcZstd 1; kInvalidArgument else

class McRecord {
 public:
  // `block` has a surface iff it is not all zero (cases 0/255 are stored as zero voxels).
  McRecord(BlockKey key, uint64_t version, uint64_t surface_until, const McBlock& block);

  BlockKey key() const { return key_; }
  // The scene's model version that published this record.
  uint64_t version() const { return version_; }
  bool surface() const { return block_ != nullptr; }
  // Without surface: the model version up to which the key last had a surface (0 = never).
  // A session created at a later version cannot hold the key, so it is not told to remove it.
  uint64_t surface_until() const { return surface_until_; }
  // The block (surface records only).
  const McBlock& block() const { return *block_; }

  // The block's per-block payload in `codec` (surface records only): encoded by the first
  // caller, shared by all later ones.
  std::span<const uint8_t> payload(codec::CodecId codec) const;
  // Encodes the payload now (the scene does this when it publishes, off the request path).
  void prepare(codec::CodecId codec) const { payload(codec); }

 private:
  struct Payload {
    std::once_flag once;
    std::vector<uint8_t> bytes;
  };

  BlockKey key_;
  uint64_t version_;
  uint64_t surface_until_;
  std::unique_ptr<const McBlock> block_;
  mutable std::array<Payload, kMcCodecCount> payloads_;
};

}  // namespace slamcast::model_server
