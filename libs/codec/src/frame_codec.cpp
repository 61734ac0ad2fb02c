#include "slamcast/codec/frame_codec.h"

#include <cstring>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>

#include "slamcast/core/error.h"
#include "wire.h"
#include "zstd_frames.h"

namespace slamcast::codec {
namespace {

constexpr uint32_t kDepthZstdMagic = 0x5A444353;  // "SCDZ"
constexpr uint32_t kColourRawMagic = 0x52434353;  // "SCCR"

[[noreturn]] void invalid(const std::string& message) { throw_error(ErrorCode::kInvalidArgument, message); }

void check_size(int width, int height, const FrameLimits& limits, const char* what) {
  if (width <= 0 || height <= 0) invalid(std::string(what) + ": empty image");
  if (width > limits.max_width || height > limits.max_height) {
    invalid(std::string(what) + ": " + std::to_string(width) + "x" + std::to_string(height) +
            " exceeds the decoder's limit");
  }
}

void check_encode_size(int width, int height, size_t values, size_t per_pixel, const char* what) {
  if (width <= 0 || height <= 0 || width > 65535 || height > 65535) invalid(std::string(what) + ": bad image size");
  if (values != static_cast<size_t>(width) * height * per_pixel) invalid(std::string(what) + ": pixel count disagrees");
}

uint32_t be32(const uint8_t* p) { return uint32_t{p[0]} << 24 | uint32_t{p[1]} << 16 | uint32_t{p[2]} << 8 | p[3]; }

// Width, height, bit depth and colour type from the IHDR chunk that must open a PNG.
void png_header(std::span<const uint8_t> d, int& width, int& height, int& bit_depth, int& colour_type) {
  static constexpr uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  if (d.size() < 33 || std::memcmp(d.data(), kSignature, 8) != 0 || be32(d.data() + 8) != 13 ||
      std::memcmp(d.data() + 12, "IHDR", 4) != 0) {
    invalid("png16 depth: not a PNG");
  }
  const uint32_t w = be32(d.data() + 16), h = be32(d.data() + 20);
  if (w > 65535 || h > 65535) invalid("png16 depth: image too large");
  width = static_cast<int>(w);
  height = static_cast<int>(h);
  bit_depth = d[24];
  colour_type = d[25];
}

// Width, height and component count from the first start-of-frame marker of a JPEG.
void jpeg_header(std::span<const uint8_t> d, int& width, int& height, int& components) {
  if (d.size() < 4 || d[0] != 0xFF || d[1] != 0xD8) invalid("jpeg colour: not a JPEG");
  // libjpeg decodes a cut-off stream without an error (the missing rows grey): the end-of-image
  // marker must close the payload.
  if (d[d.size() - 2] != 0xFF || d[d.size() - 1] != 0xD9) invalid("jpeg colour: truncated (no end-of-image marker)");
  size_t pos = 2;
  while (pos + 4 <= d.size()) {
    if (d[pos] != 0xFF) invalid("jpeg colour: corrupt marker");
    const uint8_t marker = d[pos + 1];
    if (marker == 0xFF) {  // fill byte
      ++pos;
      continue;
    }
    const size_t length = size_t{d[pos + 2]} << 8 | d[pos + 3];
    if (length < 2 || pos + 2 + length > d.size()) invalid("jpeg colour: truncated");
    const bool sof = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
    if (sof) {
      if (length < 8) invalid("jpeg colour: truncated frame header");
      height = d[pos + 5] << 8 | d[pos + 6];
      width = d[pos + 7] << 8 | d[pos + 8];
      components = d[pos + 9];
      return;
    }
    if (marker == 0xD9 || marker == 0xDA) break;  // end of image or scan before any frame header
    pos += 2 + length;
  }
  invalid("jpeg colour: no frame header");
}

// Hands OpenCV the caller's buffer as the memory of the image it decodes, so that the pixels
// land there directly; an image that does not fit gets memory of OpenCV's own.
class KeptBufferAllocator : public cv::MatAllocator {
 public:
  KeptBufferAllocator(void* buffer, size_t bytes) : buffer_(static_cast<uchar*>(buffer)), bytes_(bytes) {}

  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data, size_t* step, cv::AccessFlag flags,
                         cv::UMatUsageFlags usage) const override {
    size_t total = CV_ELEM_SIZE(type);
    for (int i = dims - 1; i >= 0; --i) {
      if (step) step[i] = total;
      total *= static_cast<size_t>(sizes[i]);
    }
    if (data || total > bytes_) return cv::Mat::getStdAllocator()->allocate(dims, sizes, type, data, step, flags, usage);
    auto* u = new cv::UMatData(this);
    u->data = u->origdata = buffer_;
    u->size = total;
    return u;
  }
  bool allocate(cv::UMatData*, cv::AccessFlag, cv::UMatUsageFlags) const override { return false; }
  void deallocate(cv::UMatData* u) const override { delete u; }  // the buffer stays the caller's

 private:
  uchar* buffer_;
  size_t bytes_;
};

// Decodes into `buffer`, which holds the `rows` x `cols` image of `type` that the payload's own
// header announced. A payload OpenCV cannot decode, or decodes to another image, is
// Error(kInvalidArgument).
void imdecode_into(std::span<const uint8_t> payload, int flags, const char* what, int rows, int cols, int type,
                   void* buffer) {
  KeptBufferAllocator allocator(buffer, static_cast<size_t>(rows) * cols * CV_ELEM_SIZE(type));
  const cv::Mat encoded(1, static_cast<int>(payload.size()), CV_8UC1, const_cast<uint8_t*>(payload.data()));
  cv::Mat image;
  image.allocator = &allocator;
  try {
    cv::imdecode(encoded, flags, &image);
  } catch (const cv::Exception& e) {
    invalid(std::string(what) + ": " + e.what());
  }
  if (image.empty()) invalid(std::string(what) + ": cannot decode");
  if (image.type() != type || image.rows != rows || image.cols != cols || image.data != buffer) {
    invalid(std::string(what) + ": decoded image disagrees with its header");
  }
}

}  // namespace

std::string_view depth_codec_name(DepthCodec codec) {
  switch (codec) {
    case DepthCodec::kPng16:
      return "png16";
    case DepthCodec::kZstd:
      return "zstd";
  }
  return "unknown";
}

std::string_view colour_codec_name(ColourCodec codec) {
  switch (codec) {
    case ColourCodec::kJpeg:
      return "jpeg";
    case ColourCodec::kRaw:
      return "raw";
  }
  return "unknown";
}

DepthCodec depth_codec_from_name(std::string_view name) {
  if (name == "png16") return DepthCodec::kPng16;
  if (name == "zstd") return DepthCodec::kZstd;
  invalid("unknown depth codec '" + std::string(name) + "'");
}

ColourCodec colour_codec_from_name(std::string_view name) {
  if (name == "jpeg") return ColourCodec::kJpeg;
  if (name == "raw") return ColourCodec::kRaw;
  invalid("unknown colour codec '" + std::string(name) + "'");
}

std::vector<uint8_t> encode_depth(const DepthImage& image, DepthCodec codec, const FrameEncodeOptions& options) {
  check_encode_size(image.width, image.height, image.pixels.size(), 1, "encode_depth");
  if (codec == DepthCodec::kPng16) {
    const cv::Mat mat(image.height, image.width, CV_16UC1, const_cast<uint16_t*>(image.pixels.data()));
    std::vector<uint8_t> out;
    if (!cv::imencode(".png", mat, out, {cv::IMWRITE_PNG_COMPRESSION, options.png_compression})) {
      throw_error(ErrorCode::kInternal, "encode_depth: PNG encoding failed");
    }
    return out;
  }
  if (codec != DepthCodec::kZstd) invalid("encode_depth: unknown codec");
  std::vector<uint8_t> diff(image.pixels.size() * 2);
  for (int y = 0; y < image.height; ++y) {
    uint16_t prev = 0;
    for (int x = 0; x < image.width; ++x) {
      const size_t i = static_cast<size_t>(y) * image.width + x;
      const auto d = static_cast<uint16_t>(image.pixels[i] - prev);
      prev = image.pixels[i];
      diff[2 * i] = static_cast<uint8_t>(d);
      diff[2 * i + 1] = static_cast<uint8_t>(d >> 8);
    }
  }
  std::vector<uint8_t> out;
  detail::put_u32(out, kDepthZstdMagic);
  detail::put_u16(out, static_cast<uint16_t>(image.width));
  detail::put_u16(out, static_cast<uint16_t>(image.height));
  detail::zstd_append(diff.data(), diff.size(), options.zstd_level, out);
  return out;
}

void decode_depth_into(std::span<const uint8_t> payload, DepthCodec codec, const FrameLimits& limits, DepthImage& out) {
  if (codec == DepthCodec::kPng16) {
    int bit_depth = 0, colour_type = 0;
    png_header(payload, out.width, out.height, bit_depth, colour_type);
    check_size(out.width, out.height, limits, "png16 depth");
    if (bit_depth != 16 || colour_type != 0) invalid("png16 depth: not a 16-bit greyscale PNG");
    out.pixels.resize(static_cast<size_t>(out.width) * out.height);
    imdecode_into(payload, cv::IMREAD_UNCHANGED, "png16 depth", out.height, out.width, CV_16UC1, out.pixels.data());
    return;
  }
  if (codec != DepthCodec::kZstd) invalid("decode_depth: unknown codec");
  detail::Reader r(payload, "zstd depth");
  if (r.u32() != kDepthZstdMagic) r.fail("bad magic");
  out.width = r.u16();
  out.height = r.u16();
  check_size(out.width, out.height, limits, "zstd depth");
  const size_t bytes = static_cast<size_t>(out.width) * out.height * 2;
  // The differences decompress into the pixels' own bytes (two per pixel, little endian) and
  // are summed up in place.
  out.pixels.resize(static_cast<size_t>(out.width) * out.height);
  auto* diff = reinterpret_cast<uint8_t*>(out.pixels.data());
  detail::zstd_exact(r.bytes(r.remaining()), diff, bytes, "zstd depth");
  for (int y = 0; y < out.height; ++y) {
    uint16_t prev = 0;
    for (int x = 0; x < out.width; ++x) {
      const size_t i = static_cast<size_t>(y) * out.width + x;
      prev = static_cast<uint16_t>(prev + (diff[2 * i] | diff[2 * i + 1] << 8));
      out.pixels[i] = prev;
    }
  }
}

DepthImage decode_depth(std::span<const uint8_t> payload, DepthCodec codec, const FrameLimits& limits) {
  DepthImage out;
  decode_depth_into(payload, codec, limits, out);
  return out;
}

std::vector<uint8_t> encode_colour(const ColourImage& image, ColourCodec codec, const FrameEncodeOptions& options) {
  check_encode_size(image.width, image.height, image.rgb.size(), 3, "encode_colour");
  std::vector<uint8_t> out;
  if (codec == ColourCodec::kRaw) {
    detail::put_u32(out, kColourRawMagic);
    detail::put_u16(out, static_cast<uint16_t>(image.width));
    detail::put_u16(out, static_cast<uint16_t>(image.height));
    out.insert(out.end(), image.rgb.begin(), image.rgb.end());
    return out;
  }
  if (codec != ColourCodec::kJpeg) invalid("encode_colour: unknown codec");
  if (options.jpeg_quality < 1 || options.jpeg_quality > 100) invalid("encode_colour: JPEG quality must be 1..100");
  const cv::Mat rgb(image.height, image.width, CV_8UC3, const_cast<uint8_t*>(image.rgb.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  if (!cv::imencode(".jpg", bgr, out, {cv::IMWRITE_JPEG_QUALITY, options.jpeg_quality})) {
    throw_error(ErrorCode::kInternal, "encode_colour: JPEG encoding failed");
  }
  return out;
}

void decode_colour_into(std::span<const uint8_t> payload, ColourCodec codec, const FrameLimits& limits,
                        ColourImage& out) {
  if (codec == ColourCodec::kRaw) {
    detail::Reader r(payload, "raw colour");
    if (r.u32() != kColourRawMagic) r.fail("bad magic");
    out.width = r.u16();
    out.height = r.u16();
    check_size(out.width, out.height, limits, "raw colour");
    const size_t bytes = static_cast<size_t>(out.width) * out.height * 3;
    if (r.remaining() != bytes) r.fail("pixel data size disagrees with the image size");
    const auto pixels = r.bytes(bytes);
    out.rgb.assign(pixels.begin(), pixels.end());
    return;
  }
  if (codec != ColourCodec::kJpeg) invalid("decode_colour: unknown codec");
  int components = 0;
  jpeg_header(payload, out.width, out.height, components);
  check_size(out.width, out.height, limits, "jpeg colour");
  if (components != 3) invalid("jpeg colour: not a three-component image");
  out.rgb.resize(static_cast<size_t>(out.width) * out.height * 3);
  imdecode_into(payload, cv::IMREAD_COLOR | cv::IMREAD_IGNORE_ORIENTATION, "jpeg colour", out.height, out.width,
                CV_8UC3, out.rgb.data());
  cv::Mat pixels(out.height, out.width, CV_8UC3, out.rgb.data());
  cv::cvtColor(pixels, pixels, cv::COLOR_BGR2RGB);  // OpenCV decodes BGR; swapped in place
}

ColourImage decode_colour(std::span<const uint8_t> payload, ColourCodec codec, const FrameLimits& limits) {
  ColourImage out;
  decode_colour_into(payload, codec, limits, out);
  return out;
}

}  // namespace slamcast::codec
