#include "slamcast/model_server/mc_record.h"

#include "slamcast/core/error.h"

namespace slamcast::model_server {

size_t mc_codec_index(codec::CodecId codec) {
  switch (codec) {
    case codec::CodecId::kMcCompact: return 0;
    case codec::CodecId::kMcZstd: return 1;
    default: throw Error(ErrorCode::kInvalidArgument, "not an MC block codec");
  }
}

McRecord::McRecord(BlockKey key, uint64_t version, uint64_t surface_until, const McBlock& block)
    : key_(key),
      version_(version),
      surface_until_(surface_until),
      block_(block.empty() ? nullptr : std::make_unique<const McBlock>(block)) {}

std::span<const uint8_t> McRecord::payload(codec::CodecId codec) const {
  require(block_ != nullptr, ErrorCode::kFailedPrecondition, "an MC record without surface has no payload");
  Payload& p = payloads_[mc_codec_index(codec)];
  std::call_once(p.once, [&] { codec::encode_mc_block(codec, *block_, p.bytes); });
  return p.bytes;
}

}  // namespace slamcast::model_server
