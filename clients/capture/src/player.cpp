#include "slamcast/capture/player.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <condition_variable>
#include <fstream>
#include <iterator>
#include <mutex>
#include <thread>

#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"
#include "slamcast/dataset/dataset.h"
#include "slamcast/dataset/image_io.h"
#include "slamcast/rpc/proto_convert.h"
#include "slamcast/rpc/stream.h"
#include "slamcast/v1/capture.grpc.pb.h"

namespace slamcast::capture {
namespace {

using Clock = std::chrono::steady_clock;
constexpr size_t kMaxRejections = 16;
constexpr auto kProgressInterval = std::chrono::milliseconds(50);

std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::kNotFound, "cannot read " + path.string());
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

bool has_extension(const std::filesystem::path& path, std::initializer_list<const char*> extensions) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  for (const char* e : extensions) {
    if (ext == e) return true;
  }
  return false;
}

v1::ColorCodec proto_colour(codec::ColourCodec codec) {
  return codec == codec::ColourCodec::kJpeg ? v1::COLOR_CODEC_JPEG : v1::COLOR_CODEC_RAW_RGB8;
}

void set_colour(const dataset::ColorImage& image, const FeedOptions& options, v1::RgbdFrame& out) {
  codec::ColourImage colour{image.width(), image.height(), {}};
  colour.rgb.resize(image.pixel_count() * 3);
  std::memcpy(colour.rgb.data(), image.data(), colour.rgb.size());
  codec::FrameEncodeOptions encode;
  encode.jpeg_quality = options.jpeg_quality;
  const std::vector<uint8_t> bytes = codec::encode_colour(colour, options.colour_codec, encode);
  auto* c = out.mutable_color();
  c->set_codec(proto_colour(options.colour_codec));
  c->set_width(static_cast<uint32_t>(image.width()));
  c->set_height(static_cast<uint32_t>(image.height()));
  c->set_data(reinterpret_cast<const char*>(bytes.data()), bytes.size());
}

void set_depth_zstd(const dataset::RawDepthImage& raw, v1::RgbdFrame& out) {
  codec::DepthImage depth{raw.width(), raw.height(), std::vector<uint16_t>(raw.pixels().begin(), raw.pixels().end())};
  const std::vector<uint8_t> bytes = codec::encode_depth(depth, codec::DepthCodec::kZstd);
  auto* d = out.mutable_depth();
  d->set_codec(v1::DEPTH_CODEC_ZSTD16);
  d->set_width(static_cast<uint32_t>(raw.width()));
  d->set_height(static_cast<uint32_t>(raw.height()));
  d->set_data(reinterpret_cast<const char*>(bytes.data()), bytes.size());
}

class DatasetFeed final : public FrameFeed {
 public:
  DatasetFeed(dataset::Dataset data, const FeedOptions& options) : data_(std::move(data)), options_(options) {}

  size_t size() const override { return data_.size(); }

  v1::CaptureHello hello() const override {
    v1::CaptureHello hello;
    rpc::to_proto(data_.intrinsics(), *hello.mutable_depth_intrinsics());
    const auto& conversion = data_.index().depth_conversion;
    hello.set_depth_scale(conversion.scale);
    if (conversion.min_depth > 0) hello.set_depth_min(conversion.min_depth);
    if (std::isfinite(conversion.max_depth)) hello.set_depth_max(conversion.max_depth);
    return hello;
  }

  bool has_poses() const override {
    for (const auto& entry : data_.index().frames) {
      if (!entry.ground_truth) return false;
    }
    return !data_.index().frames.empty();
  }

  v1::RgbdFrame frame(size_t i, bool with_pose) const override {
    if (i >= size()) throw Error(ErrorCode::kOutOfRange, "frame " + std::to_string(i) + " of " + std::to_string(size()));
    const dataset::FrameEntry& entry = data_.index().frames[i];
    const Intrinsics& k = data_.intrinsics();
    v1::RgbdFrame out;
    out.set_sequence(i + 1);
    out.set_timestamp(entry.timestamp);
    // The sensor's raw values as they are: the service applies the depth scale and range.
    if (has_extension(entry.depth, {".png"})) {
      auto* d = out.mutable_depth();
      d->set_codec(v1::DEPTH_CODEC_PNG16);
      d->set_width(static_cast<uint32_t>(k.width));
      d->set_height(static_cast<uint32_t>(k.height));
      d->set_data(read_file(entry.depth));
    } else {
      set_depth_zstd(dataset::read_depth_image(entry.depth), out);
    }
    if (options_.send_colour && !entry.color.empty()) {
      if (has_extension(entry.color, {".jpg", ".jpeg"}) && options_.colour_codec == codec::ColourCodec::kJpeg) {
        auto* c = out.mutable_color();
        c->set_codec(v1::COLOR_CODEC_JPEG);
        c->set_width(static_cast<uint32_t>(k.width));
        c->set_height(static_cast<uint32_t>(k.height));
        c->set_data(read_file(entry.color));
      } else {
        set_colour(dataset::read_color_image(entry.color), options_, out);
      }
    }
    if (with_pose && entry.ground_truth) rpc::to_proto(*entry.ground_truth, *out.mutable_pose());
    return out;
  }

 private:
  dataset::Dataset data_;
  FeedOptions options_;
};

class SyntheticFeed final : public FrameFeed {
 public:
  static constexpr float kDepthScale = 5000.0f;  // 0.2 mm units, up to 13 m

  SyntheticFeed(const dataset::SyntheticOptions& synthetic, const FeedOptions& options)
      : sequence_(synthetic), options_(options) {}

  size_t size() const override { return sequence_.size(); }
  bool has_poses() const override { return true; }

  v1::CaptureHello hello() const override {
    v1::CaptureHello hello;
    rpc::to_proto(sequence_.intrinsics(), *hello.mutable_depth_intrinsics());
    hello.set_depth_scale(kDepthScale);
    return hello;
  }

  v1::RgbdFrame frame(size_t i, bool with_pose) const override {
    const dataset::Frame rendered = sequence_.render(i, &ThreadPool::shared());
    dataset::DepthConversion conversion;
    conversion.scale = kDepthScale;
    v1::RgbdFrame out;
    out.set_sequence(i + 1);
    out.set_timestamp(rendered.timestamp);
    set_depth_zstd(conversion.to_raw(rendered.depth), out);
    if (options_.send_colour && rendered.has_color()) set_colour(rendered.color, options_, out);
    if (with_pose && rendered.ground_truth) rpc::to_proto(*rendered.ground_truth, *out.mutable_pose());
    return out;
  }

 private:
  dataset::SyntheticSequence sequence_;
  FeedOptions options_;
};

// The client side of one Capture call.
class CaptureCall final : public rpc::ClientBidiStream<v1::CaptureRequest, v1::CaptureResponse> {
 public:
  explicit CaptureCall(bool answer_textures) : ClientBidiStream(rpc::QueueLimits{8, 0}), answer_(answer_textures) {}

  std::mutex mutex;
  std::condition_variable changed;
  std::optional<v1::CaptureAccepted> accepted;
  std::optional<v1::CaptureComplete> complete;
  Progress progress;
  std::vector<v1::FrameAck> rejections;
  std::vector<v1::ResetNotice> resets;
  bool writable = true;
  bool over = false;
  // The colour of the frame sent last, for texture requests.
  std::optional<v1::TextureImage> texture;
  v1::Intrinsics colour_intrinsics;

 protected:
  void on_message(v1::CaptureResponse& response) override {
    std::optional<v1::CaptureRequest> answer;
    {
      std::lock_guard lock(mutex);
      switch (response.message_case()) {
        case v1::CaptureResponse::kAccepted: accepted = response.accepted(); break;
        case v1::CaptureResponse::kAck: {
          const v1::FrameAck& ack = response.ack();
          ++progress.acknowledged;
          progress.tracking = ack.tracking();
          progress.fused = ack.frames_fused();
          progress.dropped = ack.frames_dropped();
          if (ack.model_blocks() != 0) progress.model_blocks = ack.model_blocks();
          if (ack.result() == v1::FRAME_RESULT_REJECTED) {
            ++progress.rejected;
            if (rejections.size() < kMaxRejections) rejections.push_back(ack);
          }
          if (ack.result() == v1::FRAME_RESULT_TRACKING_LOST) ++progress.tracking_lost;
          break;
        }
        case v1::CaptureResponse::kTextureRequest:
          if (answer_ && texture) {
            answer.emplace();
            *answer->mutable_texture() = *texture;
            answer->mutable_texture()->set_request_id(response.texture_request().request_id());
          }
          break;
        case v1::CaptureResponse::kReset:
          resets.push_back(response.reset());
          spdlog::info("reset {} by '{}': {} blocks removed", response.reset().reset_id(),
                       response.reset().requested_by(), response.reset().removed_blocks());
          break;
        case v1::CaptureResponse::kComplete: complete = response.complete(); break;
        case v1::CaptureResponse::kError:
          spdlog::warn("service: {} (code {})", response.error().message(), response.error().code());
          break;
        default: break;
      }
    }
    changed.notify_all();
    // A full queue drops the answer: the viewer's request then times out.
    if (answer) send(std::move(*answer));
  }
  void on_writable() override {
    {
      std::lock_guard lock(mutex);
      writable = true;
    }
    changed.notify_all();
  }
  void on_done(const grpc::Status&) override {
    {
      std::lock_guard lock(mutex);
      over = true;
    }
    changed.notify_all();
  }

 private:
  const bool answer_;
};

// Waits for the end of the call and for its reactor to be gone: gRPC runs OnDone on its own
// thread, and a process that exits while it still runs trips over gRPC's shutdown.
grpc::Status settle(std::shared_ptr<CaptureCall>& call) {
  const grpc::Status status = call->wait();
  std::weak_ptr<CaptureCall> gone = call;
  call.reset();
  const auto deadline = Clock::now() + std::chrono::seconds(2);
  while (!gone.expired() && Clock::now() < deadline) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  return status;
}

double since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

PlayResult play_impl(v1::CaptureHello hello, size_t count, const std::function<v1::RgbdFrame(size_t)>& frame_at,
                     const std::shared_ptr<grpc::Channel>& channel, const PlayOptions& options,
                     const std::function<void(const Progress&)>& on_progress) {
  PlayResult result;
  hello.set_scene_id(options.scene_id);
  hello.set_device_name(options.device_name);
  auto* o = hello.mutable_options();
  o->set_voxel_size(options.voxel_size);
  o->set_truncation_distance(options.truncation);
  o->set_use_provided_poses(options.send_poses);
  o->set_answers_texture_requests(options.answer_texture_requests);

  auto call = std::make_shared<CaptureCall>(options.answer_texture_requests);
  call->colour_intrinsics = hello.has_color_intrinsics() ? hello.color_intrinsics() : hello.depth_intrinsics();
  auto stub = v1::Capture::NewStub(channel);
  v1::CaptureRequest first;
  *first.mutable_hello() = hello;
  call->send(std::move(first));
  call->start([&](grpc::ClientContext* context, grpc::ClientBidiReactor<v1::CaptureRequest, v1::CaptureResponse>* r) {
    stub->async()->Stream(context, r);
  });

  std::unique_lock lock(call->mutex);
  if (!call->changed.wait_for(lock, options.accept_timeout, [&] { return call->accepted || call->over; })) {
    lock.unlock();
    call->cancel();
    result.status = grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED, "the service did not accept the capture in time");
    settle(call);
    return result;
  }
  if (!call->accepted) {
    lock.unlock();
    result.status = settle(call);
    return result;
  }
  result.accepted = *call->accepted;
  const uint32_t window = options.window != 0 ? options.window : result.accepted.max_frames_in_flight() + 1;
  const auto start = Clock::now();
  auto last_progress = Clock::now() - kProgressInterval;
  auto report = [&](bool force) {
    if (!on_progress || (!force && Clock::now() - last_progress < kProgressInterval)) return;
    last_progress = Clock::now();
    Progress copy = call->progress;
    copy.seconds = since(start);
    lock.unlock();
    on_progress(copy);
    lock.lock();
  };

  // With the lock held: sends, waiting while the call's queue is full.
  auto send_waiting = [&](v1::CaptureRequest&& request) {
    while (true) {
      call->writable = false;
      lock.unlock();
      const rpc::SendResult sent = call->send(std::move(request));
      lock.lock();
      if (sent != rpc::SendResult::kFull) return;
      call->changed.wait(lock, [&] { return call->writable || call->over; });
      if (call->over) return;
    }
  };

  uint64_t last_sequence = 0;
  for (size_t i = 0; i < count && !call->over; ++i) {
    if (options.rate > 0) {
      const auto due = start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(i / options.rate));
      while (!call->over && Clock::now() < due) {
        call->changed.wait_until(lock, due, [&] { return call->over; });
        report(false);
      }
    } else {
      while (!call->over && call->progress.sent - call->progress.acknowledged >= window) {
        call->changed.wait_for(lock, std::chrono::milliseconds(100));
        report(false);
      }
    }
    if (call->over) break;
    lock.unlock();
    v1::CaptureRequest request;
    try {
      *request.mutable_frame() = frame_at(i);
    } catch (...) {
      call->cancel();
      settle(call);
      throw;
    }
    last_sequence = request.frame().sequence();
    std::optional<v1::TextureImage> texture;
    if (options.answer_texture_requests && request.frame().has_color()) {
      texture.emplace();
      *texture->mutable_image() = request.frame().color();
      *texture->mutable_intrinsics() = call->colour_intrinsics;
      if (request.frame().has_pose()) *texture->mutable_pose() = request.frame().pose();
      texture->set_timestamp(request.frame().timestamp());
    }
    lock.lock();
    if (texture) call->texture = std::move(texture);
    send_waiting(std::move(request));
    ++call->progress.sent;
    report(false);
  }
  if (!call->over) {
    v1::CaptureRequest end;
    end.mutable_end()->set_last_sequence(last_sequence);
    send_waiting(std::move(end));
    lock.unlock();
    call->writes_done();
    lock.lock();
    result.seconds_to_end = since(start);
    call->progress.ending = true;
    const auto deadline = Clock::now() + options.complete_timeout;
    while (!call->over && !call->complete && Clock::now() < deadline) {
      call->changed.wait_for(lock, std::chrono::milliseconds(100));
      report(false);
    }
    if (call->complete) result.seconds_to_complete = since(start);
  }
  report(true);
  const bool timed_out = !call->over && !call->complete;
  result.progress = call->progress;
  result.progress.seconds = since(start);
  result.rejections = call->rejections;
  result.resets = call->resets;
  result.complete = call->complete;
  lock.unlock();
  if (timed_out) {
    call->cancel();
    settle(call);
    result.status = grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED, "the service did not complete the capture in time");
    return result;
  }
  result.status = settle(call);
  return result;
}

}  // namespace

std::unique_ptr<FrameFeed> open_dataset_feed(const std::filesystem::path& root, const dataset::DatasetOptions& slice,
                                             const FeedOptions& options) {
  return std::make_unique<DatasetFeed>(dataset::open_dataset(root, slice), options);
}

std::unique_ptr<FrameFeed> synthetic_feed(const dataset::SyntheticOptions& synthetic, const FeedOptions& options) {
  return std::make_unique<SyntheticFeed>(synthetic, options);
}

PlayResult play(const FrameFeed& feed, const std::shared_ptr<grpc::Channel>& channel, const PlayOptions& options,
                const std::function<void(const Progress&)>& on_progress) {
  const bool poses = options.send_poses;
  // Without provided poses the first pose still anchors the world frame.
  return play_impl(
      feed.hello(), feed.size(), [&](size_t i) { return feed.frame(i, poses || i == 0); }, channel, options,
      on_progress);
}

PlayResult play_frames(const v1::CaptureHello& hello, const std::vector<v1::RgbdFrame>& frames,
                       const std::shared_ptr<grpc::Channel>& channel, const PlayOptions& options,
                       const std::function<void(const Progress&)>& on_progress) {
  return play_impl(hello, frames.size(), [&](size_t i) { return frames[i]; }, channel, options, on_progress);
}

}  // namespace slamcast::capture
