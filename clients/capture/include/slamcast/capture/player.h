#pragma once
// The capture player: frames of a dataset folder (TUM, 7-Scenes, ICL-NUIM) or of the synthetic
// generator, encoded as the Capture protocol carries them, and a client that plays them to a
// reconstruction service or a gateway (slamcast-capture is its CLI; tests and benchmarks use
// it in-process).

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <grpcpp/channel.h>

#include "slamcast/codec/frame_codec.h"
#include "slamcast/dataset/frame_source.h"
#include "slamcast/dataset/layout.h"
#include "slamcast/dataset/synthetic_sequence.h"
#include "slamcast/v1/capture.pb.h"

namespace slamcast::capture {

struct FeedOptions {
  // Colour of frames whose files are not JPEG already (and of synthetic frames).
  codec::ColourCodec colour_codec = codec::ColourCodec::kJpeg;
  int jpeg_quality = 90;
  bool send_colour = true;
};

// Frames by position, ready to send. Dataset frames whose depth is a 16-bit PNG and whose
// colour is a JPEG are sent as the files' bytes (nothing is decoded); other files are decoded
// and encoded again (depth zstd16, colour per FeedOptions).
class FrameFeed {
 public:
  virtual ~FrameFeed() = default;
  virtual size_t size() const = 0;
  // Camera, depth scale and range of the sequence (scene id, device name and options unset).
  virtual v1::CaptureHello hello() const = 0;
  // Frame i with sequence number i + 1, its timestamp and (with_pose, when known) its pose.
  // Thread-safe. Throws Error (kOutOfRange, kNotFound, kInvalidArgument) like the readers.
  virtual v1::RgbdFrame frame(size_t i, bool with_pose) const = 0;
  // Whether every frame has a ground-truth pose.
  virtual bool has_poses() const = 0;
};

std::unique_ptr<FrameFeed> open_dataset_feed(const std::filesystem::path& root, const dataset::DatasetOptions& slice,
                                             const FeedOptions& options = {});
std::unique_ptr<FrameFeed> synthetic_feed(const dataset::SyntheticOptions& synthetic, const FeedOptions& options = {});

struct PlayOptions {
  std::string scene_id = "default";
  std::string device_name = "slamcast-capture";
  // Send the feed's ground-truth poses and let the service fuse at them; false: the service
  // tracks (the first pose, when known, still anchors the world frame).
  bool send_poses = true;
  // Frames per second; 0: as fast as the service accepts (one frame being fused plus its
  // queue in flight, so none is dropped).
  double rate = 30.0;
  // 0: the service's defaults.
  float voxel_size = 0;
  float truncation = 0;
  // The player answers texture requests with the frame it sent last.
  bool answer_texture_requests = false;
  // Frames in flight at rate 0; 0: what CaptureAccepted allows (max_frames_in_flight + 1).
  uint32_t window = 0;
  std::chrono::milliseconds accept_timeout{std::chrono::seconds(30)};
  // After EndOfCapture: how long the service may take to deliver every block.
  std::chrono::milliseconds complete_timeout{std::chrono::minutes(10)};
};

struct Progress {
  uint64_t sent = 0;
  uint64_t acknowledged = 0;
  uint64_t fused = 0;
  uint64_t dropped = 0;
  uint64_t rejected = 0;
  uint64_t tracking_lost = 0;
  uint64_t model_blocks = 0;
  v1::TrackingState tracking = v1::TRACKING_STATE_INITIALIZING;
  double seconds = 0;  // since the capture was accepted
  bool ending = false;  // EndOfCapture sent, waiting for the last blocks
};

struct PlayResult {
  grpc::Status status;  // of the capture call
  v1::CaptureAccepted accepted;
  std::optional<v1::CaptureComplete> complete;
  Progress progress;
  // The first rejections (sequence, error), for the user.
  std::vector<v1::FrameAck> rejections;
  // Resets viewers made during the capture.
  std::vector<v1::ResetNotice> resets;
  double seconds_to_end = 0;       // accepted -> EndOfCapture sent
  double seconds_to_complete = 0;  // accepted -> CaptureComplete
};

// Plays `feed` (or the frames with positions in `positions`, when not empty) over `channel`.
// `on_progress` runs on the player's thread after every acknowledgement batch (at most ~20 Hz).
// Never throws for call failures: they are in PlayResult::status.
PlayResult play(const FrameFeed& feed, const std::shared_ptr<grpc::Channel>& channel, const PlayOptions& options,
                const std::function<void(const Progress&)>& on_progress = {});

// Plays frames given directly (benchmarks: pre-encoded, sent as they are).
PlayResult play_frames(const v1::CaptureHello& hello, const std::vector<v1::RgbdFrame>& frames,
                       const std::shared_ptr<grpc::Channel>& channel, const PlayOptions& options,
                       const std::function<void(const Progress&)>& on_progress = {});

}  // namespace slamcast::capture
