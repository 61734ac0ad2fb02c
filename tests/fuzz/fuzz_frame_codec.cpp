// libFuzzer target: the RGB-D frame decoders. The first byte picks the codec (png16 / zstd
// depth, jpeg / raw colour); the rest is the payload. Decoders run with 512x512 limits and must
// return an image of the size they report or fail with kInvalidArgument. They decode into images
// kept from input to input, as a session's decoder does (whatever size the last one left).

#include <cstddef>
#include <cstdint>
#include <span>

#include "slamcast/codec/frame_codec.h"
#include "slamcast/core/error.h"

using namespace slamcast;
using namespace slamcast::codec;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::span<const uint8_t> payload(data + 1, size - 1);
  const FrameLimits limits{512, 512};
  try {
    switch (data[0] & 3) {
      case 0:
      case 1: {
        static DepthImage d;
        decode_depth_into(payload, (data[0] & 3) == 0 ? DepthCodec::kPng16 : DepthCodec::kZstd, limits, d);
        if (d.pixels.size() != static_cast<size_t>(d.width) * d.height || d.width > 512 || d.height > 512) {
          __builtin_trap();
        }
        break;
      }
      default: {
        static ColourImage c;
        decode_colour_into(payload, (data[0] & 3) == 2 ? ColourCodec::kJpeg : ColourCodec::kRaw, limits, c);
        if (c.rgb.size() != static_cast<size_t>(c.width) * c.height * 3 || c.width > 512 || c.height > 512) {
          __builtin_trap();
        }
        break;
      }
    }
  } catch (const Error& e) {
    if (e.code() != ErrorCode::kInvalidArgument) __builtin_trap();
  }
  return 0;
}
