#pragma once
// From Capture messages to what fusion consumes: the camera of a capture hello, and RgbdFrames
// decoded into dataset::Frame (depth in metres, colour RGB8 on the depth image's grid).
// Everything a client sends is checked; a problem is Error(kInvalidArgument) naming the field.
// Poses and intrinsics convert with slamcast/rpc/proto_convert.h.

#include <optional>

#include "slamcast/codec/frame_codec.h"
#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/dataset/frame.h"
#include "slamcast/v1/capture.pb.h"

namespace slamcast::reconstruction {

struct CaptureCamera {
  Intrinsics depth;
  Intrinsics color;  // the depth intrinsics when the hello gave none
  float depth_scale = 1000.0f;  // raw units per metre
  float depth_min = 0.1f;       // metres
  float depth_max = 4.0f;
};

// The camera of a hello; depth range 0 takes the defaults given.
CaptureCamera camera_from_hello(const v1::CaptureHello& hello, float default_min, float default_max);

// Decodes depth (png16 or zstd16) and colour (jpeg or raw; resampled onto the depth grid when
// the colour camera differs) of one session's frames. The codecs' images stay between frames,
// and `out`'s buffers are reused, so a decoder thread that passes the same few Frames again
// allocates nothing once the first frame has set the sizes (fresh buffers cost page faults
// that take longer than the decoding: frame_decode_bench).
class FrameDecoder {
 public:
  explicit FrameDecoder(const CaptureCamera& camera) : camera_(camera) {}

  // out.ground_truth is the frame's pose when it has one. Throws Error(kInvalidArgument);
  // `out` changes only for a valid frame.
  void decode(const v1::RgbdFrame& frame, dataset::Frame& out);

 private:
  CaptureCamera camera_;
  codec::DepthImage depth_;
  codec::ColourImage colour_;
};

}  // namespace slamcast::reconstruction
