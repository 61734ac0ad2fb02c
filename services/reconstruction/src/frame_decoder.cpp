#include "slamcast/reconstruction/frame_decoder.h"

#include <cmath>
#include <cstring>
#include <span>
#include <string>

#include "slamcast/codec/frame_codec.h"
#include "slamcast/core/error.h"
#include "slamcast/rpc/proto_convert.h"

namespace slamcast::reconstruction {
namespace {

[[noreturn]] void bad(const std::string& field, const std::string& why) {
  throw Error(ErrorCode::kInvalidArgument, field + ": " + why);
}

std::span<const uint8_t> bytes_of(const std::string& data) {
  return {reinterpret_cast<const uint8_t*>(data.data()), data.size()};
}

// Colour pixel seen by depth pixel (u, v): both cameras share viewpoint and orientation, so
// the mapping goes through the normalised image plane.
void resample_color(const codec::ColourImage& image, const Intrinsics& from, const Intrinsics& to,
                    dataset::ColorImage& out) {
  out.resize(to.width, to.height);
  const float sx = from.fx / to.fx;
  const float sy = from.fy / to.fy;
  for (int v = 0; v < to.height; ++v) {
    const int cv = static_cast<int>(std::lround((static_cast<float>(v) - to.cy) * sy + from.cy));
    Rgb8* row = out.row(v);
    if (cv < 0 || cv >= from.height) continue;
    const uint8_t* src = image.rgb.data() + static_cast<size_t>(cv) * static_cast<size_t>(from.width) * 3;
    for (int u = 0; u < to.width; ++u) {
      const int cu = static_cast<int>(std::lround((static_cast<float>(u) - to.cx) * sx + from.cx));
      if (cu < 0 || cu >= from.width) continue;
      const uint8_t* p = src + static_cast<size_t>(cu) * 3;
      row[u] = Rgb8{p[0], p[1], p[2]};
    }
  }
}

// Sensor units to metres, 0 outside the camera's range. Branch-free and in blocks of a fixed
// length, so that the compiler vectorises it at -O2 too.
void to_metres(std::span<const uint16_t> raw, const CaptureCamera& camera, float* __restrict metres) {
  const float inverse_scale = 1.0f / camera.depth_scale;
  const float low = camera.depth_min, high = camera.depth_max;
  const uint16_t* __restrict in = raw.data();
  const auto convert = [&](size_t i) {
    const float z = static_cast<float>(in[i]) * inverse_scale;
    const bool valid = (in[i] != 0) & (z >= low) & (z <= high);
    metres[i] = valid ? z : 0.0f;
  };
  constexpr size_t kBlock = 16;
  size_t i = 0;
  for (; i + kBlock <= raw.size(); i += kBlock) {
    for (size_t k = 0; k < kBlock; ++k) convert(i + k);
  }
  for (; i < raw.size(); ++i) convert(i);
}

}  // namespace

CaptureCamera camera_from_hello(const v1::CaptureHello& hello, float default_min, float default_max) {
  if (!hello.has_depth_intrinsics()) bad("hello.depth_intrinsics", "required");
  CaptureCamera camera;
  camera.depth = rpc::to_intrinsics(hello.depth_intrinsics(), "hello.depth_intrinsics");
  camera.color = hello.has_color_intrinsics() ? rpc::to_intrinsics(hello.color_intrinsics(), "hello.color_intrinsics")
                                              : camera.depth;
  if (!std::isfinite(hello.depth_scale()) || hello.depth_scale() <= 0) bad("hello.depth_scale", "must be > 0");
  camera.depth_scale = hello.depth_scale();
  camera.depth_min = hello.depth_min() != 0 ? hello.depth_min() : default_min;
  camera.depth_max = hello.depth_max() != 0 ? hello.depth_max() : default_max;
  if (!std::isfinite(camera.depth_min) || !std::isfinite(camera.depth_max) || camera.depth_min < 0 ||
      camera.depth_max <= camera.depth_min) {
    bad("hello.depth_min/depth_max", "need 0 <= depth_min < depth_max (metres)");
  }
  return camera;
}

void FrameDecoder::decode(const v1::RgbdFrame& frame, dataset::Frame& out) {
  const CaptureCamera& camera = camera_;
  if (!frame.has_depth()) bad("frame.depth", "required");
  const v1::DepthImage& depth = frame.depth();
  if (depth.width() != static_cast<uint32_t>(camera.depth.width) ||
      depth.height() != static_cast<uint32_t>(camera.depth.height)) {
    bad("frame.depth", "size " + std::to_string(depth.width()) + "x" + std::to_string(depth.height()) +
                           " differs from the depth intrinsics");
  }
  codec::DepthCodec depth_codec;
  switch (depth.codec()) {
    case v1::DEPTH_CODEC_PNG16: depth_codec = codec::DepthCodec::kPng16; break;
    case v1::DEPTH_CODEC_ZSTD16: depth_codec = codec::DepthCodec::kZstd; break;
    default: bad("frame.depth.codec", "unknown depth codec " + std::to_string(depth.codec()));
  }
  const codec::FrameLimits limits{camera.depth.width, camera.depth.height};
  codec::DepthImage& raw = depth_;
  try {
    codec::decode_depth_into(bytes_of(depth.data()), depth_codec, limits, raw);
  } catch (const Error& e) {
    bad("frame.depth", e.what());
  }
  if (raw.width != camera.depth.width || raw.height != camera.depth.height) {
    bad("frame.depth", "the encoded image is " + std::to_string(raw.width) + "x" + std::to_string(raw.height));
  }

  std::optional<Pose> pose;
  if (frame.has_pose()) pose = rpc::to_pose(frame.pose(), "frame.pose");

  codec::ColourImage& colour = colour_;
  if (frame.has_color()) {
    const v1::ColorImage& image = frame.color();
    if (image.width() != static_cast<uint32_t>(camera.color.width) ||
        image.height() != static_cast<uint32_t>(camera.color.height)) {
      bad("frame.color", "size " + std::to_string(image.width()) + "x" + std::to_string(image.height()) +
                             " differs from the colour intrinsics");
    }
    codec::ColourCodec colour_codec;
    switch (image.codec()) {
      case v1::COLOR_CODEC_JPEG: colour_codec = codec::ColourCodec::kJpeg; break;
      case v1::COLOR_CODEC_RAW_RGB8: colour_codec = codec::ColourCodec::kRaw; break;
      default: bad("frame.color.codec", "unknown colour codec " + std::to_string(image.codec()));
    }
    try {
      codec::decode_colour_into(bytes_of(image.data()), colour_codec,
                                codec::FrameLimits{camera.color.width, camera.color.height}, colour);
    } catch (const Error& e) {
      bad("frame.color", e.what());
    }
    if (colour.width != camera.color.width || colour.height != camera.color.height) {
      bad("frame.color", "the encoded image is " + std::to_string(colour.width) + "x" + std::to_string(colour.height));
    }
  }

  // Nothing throws from here on: `out` changes only for a valid frame.
  out.index = static_cast<int64_t>(frame.sequence());
  out.timestamp = frame.timestamp();
  out.intrinsics = camera.depth;
  out.ground_truth = pose;
  out.depth.resize_for_overwrite(camera.depth.width, camera.depth.height);
  to_metres(raw.pixels, camera, out.depth.data());
  if (!frame.has_color()) {
    out.color.resize(0, 0);
  } else if (camera.color == camera.depth) {
    out.color.resize_for_overwrite(camera.depth.width, camera.depth.height);
    static_assert(sizeof(Rgb8) == 3);
    std::memcpy(out.color.data(), colour.rgb.data(), colour.rgb.size());
  } else {
    resample_color(colour, camera.color, camera.depth, out.color);
  }
}

}  // namespace slamcast::reconstruction
