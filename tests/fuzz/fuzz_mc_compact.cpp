// libFuzzer target: the mc-compact block coding. An input decodes to a block (then encoding and
// decoding that block must reproduce it) or fails with kInvalidArgument. An input of exactly
// one McBlock is also encoded as a block, so the encoder meets arbitrary blocks too.

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <vector>

#include "slamcast/codec/mc_compact.h"
#include "slamcast/core/error.h"

using namespace slamcast;
using namespace slamcast::codec;

namespace {

void round_trip(const McBlock& block) {
  std::vector<uint8_t> payload;
  encode_mc_compact(block, payload);
  McBlock back;
  decode_mc_compact(payload, back);
  if (std::memcmp(&back, &block, sizeof(McBlock)) != 0) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == sizeof(McBlock)) {
    McBlock block;
    std::memcpy(block.voxels.data(), data, sizeof(McBlock));
    round_trip(block);
  }
  try {
    McBlock block;
    decode_mc_compact(std::span<const uint8_t>(data, size), block);
    round_trip(block);
  } catch (const Error& e) {
    if (e.code() != ErrorCode::kInvalidArgument) __builtin_trap();
  }
  return 0;
}
