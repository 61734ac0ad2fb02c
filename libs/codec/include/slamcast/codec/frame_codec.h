#pragma once
// RGB-D frame codecs for the capture stream (target slamcast::frame_codec, built when OpenCV
// is found; the block codecs do not need it).
//
//   depth  png16  16-bit greyscale PNG (lossless)
//          zstd   "SCDZ" | u16 width | u16 height | zstd frame of the row-wise left
//                 differences (mod 2^16, little endian) of the depth values (lossless)
//   colour jpeg   baseline JPEG of the RGB image (lossy, quality chosen by the sender)
//          raw    "SCCR" | u16 width | u16 height | width * height RGB8
//
// Decoders read the image dimensions from the payload's own header before decoding and refuse
// images larger than FrameLimits, wrong pixel formats, truncated or trailing data with
// Error(kInvalidArgument); no decoder allocates more than the limits allow.

#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

namespace slamcast::codec {

enum class DepthCodec : uint8_t { kPng16 = 1, kZstd = 2 };
enum class ColourCodec : uint8_t { kJpeg = 1, kRaw = 2 };

std::string_view depth_codec_name(DepthCodec codec);      // "png16", "zstd"
std::string_view colour_codec_name(ColourCodec codec);    // "jpeg", "raw"
DepthCodec depth_codec_from_name(std::string_view name);  // kInvalidArgument if unknown
ColourCodec colour_codec_from_name(std::string_view name);

struct DepthImage {
  int width = 0;
  int height = 0;
  std::vector<uint16_t> pixels;  // row-major, sensor units (e.g. millimetres); 0 = no depth
};

struct ColourImage {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;  // row-major RGB8
};

struct FrameLimits {
  int max_width = 4096;
  int max_height = 4096;
};

struct FrameEncodeOptions {
  int jpeg_quality = 90;    // 1..100
  int png_compression = 1;  // 0..9 (zlib level)
  int zstd_level = 1;
};

std::vector<uint8_t> encode_depth(const DepthImage& image, DepthCodec codec, const FrameEncodeOptions& options = {});
DepthImage decode_depth(std::span<const uint8_t> payload, DepthCodec codec, const FrameLimits& limits = {});

std::vector<uint8_t> encode_colour(const ColourImage& image, ColourCodec codec, const FrameEncodeOptions& options = {});
ColourImage decode_colour(std::span<const uint8_t> payload, ColourCodec codec, const FrameLimits& limits = {});

// The same decoders into an image whose buffer is kept from the last call (a stream's decode
// thread): once the first frame has set the size, decoding allocates no pixel memory and
// touches no fresh pages (fresh pages cost more than the decoding itself: frame_decode_bench).
// After an error `out` holds unspecified pixels.
void decode_depth_into(std::span<const uint8_t> payload, DepthCodec codec, const FrameLimits& limits, DepthImage& out);
void decode_colour_into(std::span<const uint8_t> payload, ColourCodec codec, const FrameLimits& limits,
                        ColourImage& out);

}  // namespace slamcast::codec
