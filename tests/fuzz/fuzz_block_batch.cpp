// libFuzzer target: block batches of every codec (MC and TSDF). Whatever decodes must
// re-encode and decode to the same blocks; everything else must be an Error.

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>

#include "slamcast/codec/block_batch.h"
#include "slamcast/core/error.h"

using namespace slamcast;
using namespace slamcast::codec;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::span<const uint8_t> input(data, size);
  const DecodeLimits limits{64};  // bounds memory per input (64 TSDF blocks = 384 KiB)
  try {
    const BatchHeader h = read_batch_header(input, limits);
    if (voxel_kind(h.codec) == VoxelKind::kMc) {
      const McBatch batch = decode_mc_batch(input, limits);
      const auto again = encode_mc_batch(h.codec, batch.keys, batch.blocks, {1, h.layout});
      const McBatch back = decode_mc_batch(again, limits);
      if (back.keys != batch.keys || back.blocks != batch.blocks) __builtin_trap();
    } else {
      const TsdfBatch batch = decode_tsdf_batch(input, limits);
      const auto again = encode_tsdf_batch(h.codec, batch.keys, batch.blocks, {1, h.layout});
      const TsdfBatch back = decode_tsdf_batch(again, limits);
      if (back.keys != batch.keys || back.blocks.size() != batch.blocks.size()) __builtin_trap();
      for (size_t i = 0; i < batch.blocks.size(); ++i) {
        if (std::memcmp(&back.blocks[i], &batch.blocks[i], sizeof(TsdfBlock)) != 0) __builtin_trap();
      }
    }
  } catch (const Error& e) {
    if (e.code() != ErrorCode::kInvalidArgument) __builtin_trap();
  }
  return 0;
}
