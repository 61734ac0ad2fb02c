// The reconstruction service's frame decoding (decode_frame) on frames as slamcast-capture sends
// them, 640x480: the synthetic room (zstd16 depth + JPEG colour, what reconstruction_bench plays)
// and 7-Scenes (the dataset's 16-bit PNG depth, colour encoded to JPEG by the feed).
//
//   frame_decode_bench [--benchmark_filter=...]
//
// DecodeFrame is a session's FrameDecoder, DecodeFrameFresh the same with fresh buffers for
// every frame (the service before it kept them); the depth and colour rows time the two codecs
// alone (into: decoding into the image of the frame before), and Imdecode is OpenCV's JPEG
// decoder by itself, the floor for the colour.

#include <benchmark/benchmark.h>

#include <optional>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "slamcast/bench/data.h"
#include "slamcast/capture/player.h"
#include "slamcast/codec/frame_codec.h"
#include "slamcast/reconstruction/frame_decoder.h"

namespace {

using namespace slamcast;

struct Frames {
  reconstruction::CaptureCamera camera;
  std::vector<v1::RgbdFrame> frames;
};

Frames load(const capture::FrameFeed& feed) {
  Frames f;
  f.camera = reconstruction::camera_from_hello(feed.hello(), 0.1f, 8.0f);
  for (size_t i = 0; i < feed.size(); ++i) f.frames.push_back(feed.frame(i, true));
  return f;
}

const Frames& frames_of(int source) {
  static const Frames synthetic = [] {
    dataset::SyntheticOptions o;
    o.frames = 30;
    o.render.noise = dataset::DepthNoise::kinect(1);
    return load(*capture::synthetic_feed(o));
  }();
  static const Frames seven_scenes = [] {
    Frames f;
    if (bench::seven_scenes_dir().empty()) return f;
    dataset::DatasetOptions slice;
    slice.count = 30;
    return load(*capture::open_dataset_feed(bench::seven_scenes_dir(), slice));
  }();
  return source == 0 ? synthetic : seven_scenes;
}

std::span<const uint8_t> bytes_of(const std::string& s) { return {reinterpret_cast<const uint8_t*>(s.data()), s.size()}; }

codec::DepthCodec depth_codec(const v1::RgbdFrame& frame) {
  return frame.depth().codec() == v1::DEPTH_CODEC_PNG16 ? codec::DepthCodec::kPng16 : codec::DepthCodec::kZstd;
}

// Runs `decode(frame)` over the frames of `source` (0 synthetic, 1 7-Scenes), one per iteration.
template <class Decode>
void over_frames(benchmark::State& state, Decode&& decode) {
  const Frames& f = frames_of(static_cast<int>(state.range(0)));
  if (f.frames.empty()) {
    state.SkipWithError("no 7scenes-300 under SLAMCAST_DATA_DIR");
    return;
  }
  size_t i = 0;
  for (auto _ : state) decode(f, f.frames[i++ % f.frames.size()]);
  state.counters["frames/s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

// A new decoder and Frame per frame: fresh buffers every time, as the service decoded before
// it kept them.
void BM_DecodeFrameFresh(benchmark::State& state) {
  over_frames(state, [](const Frames& f, const v1::RgbdFrame& frame) {
    reconstruction::FrameDecoder decoder(f.camera);
    dataset::Frame out;
    decoder.decode(frame, out);
    benchmark::DoNotOptimize(out.depth.data());
  });
}

// One decoder and two Frames taken in turn, as a session's decode thread does now.
void BM_DecodeFrame(benchmark::State& state) {
  std::optional<reconstruction::FrameDecoder> decoder;
  dataset::Frame out[2];
  size_t n = 0;
  over_frames(state, [&](const Frames& f, const v1::RgbdFrame& frame) {
    if (!decoder) decoder.emplace(f.camera);
    dataset::Frame& into = out[n++ % 2];
    decoder->decode(frame, into);
    benchmark::DoNotOptimize(into.depth.data());
  });
}

// arg 1 of `into`: decode_depth_into / decode_colour_into with the image kept between frames.
void BM_DecodeDepth(benchmark::State& state) {
  codec::DepthImage kept;
  over_frames(state, [&](const Frames&, const v1::RgbdFrame& frame) {
    if (state.range(1)) {
      codec::decode_depth_into(bytes_of(frame.depth().data()), depth_codec(frame), {}, kept);
      benchmark::DoNotOptimize(kept.pixels.data());
    } else {
      const codec::DepthImage depth = codec::decode_depth(bytes_of(frame.depth().data()), depth_codec(frame));
      benchmark::DoNotOptimize(depth.pixels.data());
    }
  });
}

void BM_DecodeColour(benchmark::State& state) {
  codec::ColourImage kept;
  over_frames(state, [&](const Frames&, const v1::RgbdFrame& frame) {
    const auto bytes = bytes_of(frame.color().data());
    if (state.range(1)) {
      codec::decode_colour_into(bytes, codec::ColourCodec::kJpeg, {}, kept);
      benchmark::DoNotOptimize(kept.rgb.data());
    } else {
      const codec::ColourImage colour = codec::decode_colour(bytes, codec::ColourCodec::kJpeg);
      benchmark::DoNotOptimize(colour.rgb.data());
    }
  });
}

void BM_Imdecode(benchmark::State& state) {
  over_frames(state, [](const Frames&, const v1::RgbdFrame& frame) {
    const std::string& data = frame.color().data();
    const cv::Mat encoded(1, static_cast<int>(data.size()), CV_8UC1, const_cast<char*>(data.data()));
    const cv::Mat bgr = cv::imdecode(encoded, cv::IMREAD_COLOR);
    benchmark::DoNotOptimize(bgr.data);
  });
}

void sources(benchmark::internal::Benchmark* b) {
  b->ArgName("7scenes")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();
}

void sources_into(benchmark::internal::Benchmark* b) {
  b->ArgNames({"7scenes", "into"})->ArgsProduct({{0, 1}, {0, 1}})->Unit(benchmark::kMillisecond)->UseRealTime();
}

BENCHMARK(BM_DecodeFrameFresh)->Apply(sources);
BENCHMARK(BM_DecodeFrame)->Apply(sources);
BENCHMARK(BM_DecodeDepth)->Apply(sources_into);
BENCHMARK(BM_DecodeColour)->Apply(sources_into);
BENCHMARK(BM_Imdecode)->Apply(sources);

}  // namespace

BENCHMARK_MAIN();
