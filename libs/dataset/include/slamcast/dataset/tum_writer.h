#pragma once
// Writing RGB-D sequences in the TUM RGB-D layout (slamcast::dataset, needs
// OpenCV): rgb/ and depth/ PNGs named by timestamp, rgb.txt, depth.txt,
// groundtruth.txt and intrinsics.txt, which index_dataset() reads back.

#include <cstddef>
#include <filesystem>
#include <mutex>
#include <optional>
#include <vector>

#include "slamcast/core/thread_pool.h"
#include "slamcast/dataset/frame.h"
#include "slamcast/dataset/frame_source.h"
#include "slamcast/dataset/synthetic_sequence.h"
#include "slamcast/dataset/trajectory.h"

namespace slamcast::dataset {

class TumWriter {
 public:
  // Creates `root` (and rgb/, depth/); refuses (kAlreadyExists) a folder that
  // already holds a depth.txt, so no dataset is overwritten. Depth is stored
  // as round(metres * depth_scale).
  TumWriter(const std::filesystem::path& root, const Intrinsics& intrinsics, float depth_scale = 5000.0f);
  ~TumWriter();
  TumWriter(const TumWriter&) = delete;
  TumWriter& operator=(const TumWriter&) = delete;

  // Writes the images of one frame (thread-safe: frames may be written from
  // several threads; the lists are sorted by timestamp when finished).
  // Throws kInvalidArgument when its size or intrinsics differ from the writer's.
  void write(const Frame& frame);
  // Writes rgb.txt, depth.txt, groundtruth.txt (frames with a pose) and
  // intrinsics.txt. Called by the destructor if not called before (errors then
  // are swallowed, so call it).
  void finish();

 private:
  struct Entry {
    double timestamp;
    bool has_color;
    std::optional<Pose> pose;
  };
  std::filesystem::path root_;
  Intrinsics intrinsics_;
  DepthConversion conversion_;
  std::vector<Entry> entries_;
  std::mutex mutex_;
  bool finished_ = false;
};

// Every frame of `source` (produced on `pool`) in the TUM layout at `root`.
void write_tum_dataset(const std::filesystem::path& root, const FrameSource& source, float depth_scale = 5000.0f,
                       ThreadPool& pool = ThreadPool::shared());

struct SyntheticWriteOptions {
  float depth_scale = 5000.0f;
  // Ground-truth surface sample written as surface.ply; 0 = none.
  float surface_spacing = 0.01f;
};

// write_tum_dataset() of the sequence plus surface.ply, a dense sample of the
// true surface with normals.
void write_synthetic_sequence(const std::filesystem::path& root, const SyntheticSequence& sequence,
                              const SyntheticWriteOptions& options = {}, ThreadPool& pool = ThreadPool::shared());

}  // namespace slamcast::dataset
