#pragma once
// FusionPipeline: voxel-block-hashing reconstruction of one capture session
// (paper section 4.1): tracking, allocation, TSDF integration, raycasting,
// swap-out to host storage, the stream set of finished blocks and its EMA
// prefetch, package extraction and scene reset. CPU or CUDA backend, one
// algorithm (libs/fusion/README.md).
//
// Threads: process(), finish(), reset_visible() and raycast() are called by one
// thread at a time (the session's owner). extract_package(), queue_all_blocks(),
// stream_set_size(), block_count(), blocks(), for_each_block() and stats() may
// be called from any other thread at the same time as those: extraction and
// block reads see every block in the state of one moment between two frames'
// integration steps.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/core/voxel.h"
#include "slamcast/dataset/frame.h"
#include "slamcast/dataset/image.h"
#include "slamcast/fusion/options.h"

namespace slamcast::fusion {

enum class TrackingState : uint8_t {
  kGiven,    // the caller's pose was used
  kInitial,  // first frame without a given pose: FusionOptions::initial_pose
  kTracked,  // ICP against the model
  kLost,     // ICP failed a check: the frame was not integrated, the pose is the last good one
};
std::string_view to_string(TrackingState state);

// Milliseconds per stage of one process() call.
struct StageTimings {
  double upload_ms = 0;       // upload (and range filter on the CPU)
  double raycast_ms = 0;      // model raycast at the previous pose (tracking only; device time on CUDA)
  double icp_ms = 0;          // depth pyramid and the ICP loop (tracking only; device time on CUDA)
  double allocation_ms = 0;   // visible blocks, new blocks, swap-in
  double integration_ms = 0;  // device time on CUDA
  double swap_out_ms = 0;     // swap-out, stream-set queueing, prefetch (CUDA: and integration's launch and wait)
  double total_ms = 0;
};

struct IcpReport {
  int iterations = 0;          // Gauss-Newton steps over all levels
  float residual = 0;          // RMS point-to-plane residual at the finest level (metres)
  float inlier_ratio = 0;      // inlier pairs / valid pixels at the finest level
  uint32_t inliers = 0;
};

struct FrameResult {
  int64_t frame_number = 0;  // 0, 1, ... per pipeline
  Pose pose;                 // camera-to-world used for integration (or the last good one when lost)
  TrackingState tracking = TrackingState::kGiven;
  bool integrated = false;   // false when tracking was lost or the pool was exhausted
  // The frame's blocks did not fit the active pool even after evicting every
  // block not in view: nothing of this frame was allocated or integrated (the
  // model is unchanged). Use a larger FusionOptions::pool_blocks.
  bool pool_exhausted = false;
  IcpReport icp;
  uint32_t visible_blocks = 0;  // blocks inside the truncation band of this frame's depth
  uint32_t new_blocks = 0;
  uint32_t swapped_in = 0;
  uint32_t swapped_out = 0;
  bool prefetched = false;      // the visible blocks were queued (EMA rule)
  double stream_set_ema = 0;    // EMA of the stream-set size after this frame
  StageTimings timings;
  // CUDA backend: times the host waited for the device during this frame (the
  // backend's stream and event synchronisations, and one per host call on the
  // block map or stream set; a concurrent extraction's count too). 0 on the CPU.
  uint32_t host_waits = 0;
};

// One block and its voxels.
struct BlockRecord {
  BlockKey key;
  TsdfBlock block;
};

// Blocks taken out of the stream set: keys[i] has voxels blocks[i].
struct Package {
  std::vector<BlockKey> keys;
  std::vector<TsdfBlock> blocks;
  size_t size() const { return keys.size(); }
  bool empty() const { return keys.empty(); }
};

// The model seen from a pose: per pixel depth (camera z, metres; 0 = no
// surface), unit normal in camera coordinates (0 where no surface) and colour.
struct RaycastImage {
  Intrinsics intrinsics;
  dataset::Image<float> depth;
  dataset::Image<Vec3f> normal;
  dataset::ColorImage color;
};

struct PipelineStats {
  uint64_t frames = 0;
  uint64_t integrated_frames = 0;
  uint64_t lost_frames = 0;
  uint64_t exhausted_frames = 0;
  size_t blocks = 0;           // all blocks (pool + host storage)
  size_t resident_blocks = 0;  // in the active pool
  size_t host_blocks = 0;      // in host swap storage
  uint64_t swapped_out = 0;    // totals since construction
  uint64_t swapped_in = 0;
  uint64_t extracted = 0;      // blocks handed out by extract_package
  size_t pool_bytes = 0;       // active pool (device memory on CUDA), reserved
  size_t host_storage_bytes = 0;   // in use and in the paged-in reserve
  uint64_t host_chunks_on_demand = 0;  // 1.5 MiB chunks swap-out faulted in itself
  size_t index_bytes = 0;      // hash map and stream set
};

class FusionPipeline {
 public:
  // Throws Error(kInvalidArgument) for bad options, Error(kUnavailable) for the
  // CUDA backend without CUDA, Error(kResourceExhausted) when the pool does not fit.
  explicit FusionPipeline(const FusionOptions& options = {});
  ~FusionPipeline();
  FusionPipeline(const FusionPipeline&) = delete;
  FusionPipeline& operator=(const FusionPipeline&) = delete;

  const FusionOptions& options() const;

  // Tracks (unless given_pose), allocates, integrates, swaps out and queues.
  // Depth in metres (0 = invalid), colour RGB8 of the same size or empty.
  // Throws Error(kInvalidArgument) for an empty frame, sizes that disagree with
  // the intrinsics, or invalid intrinsics; nothing changes then.
  FrameResult process(const dataset::Frame& frame, std::optional<Pose> given_pose = std::nullopt);

  // Blocks waiting in the stream set.
  size_t stream_set_size() const;
  // Takes up to max_blocks keys out of the stream set with their current voxels.
  Package extract_package(size_t max_blocks);
  // Same into `out` (its buffers reused); returns the number of blocks.
  size_t extract_package(size_t max_blocks, Package& out);

  // End of capture: queues every block changed since it was last extracted,
  // visible or not. Returns how many keys are in the stream set then.
  size_t finish();

  // Queues every block of the model, in the pool or in host storage, extracted
  // before or not, so that extraction hands out the whole model once more (a
  // capture whose scene moved to another model server sends it all there).
  // Returns how many keys are in the stream set then.
  size_t queue_all_blocks();

  // Deletes the blocks visible in the last processed frame (pool, host storage
  // and stream set) and returns their keys, sorted.
  std::vector<BlockKey> reset_visible();
  // The same for the visible blocks `selected` picks (a scene reset of a region;
  // every one when `selected` is empty). The others stay visible: the next frame
  // tracks against them (after a reset of every visible block it starts over at
  // the last pose).
  std::vector<BlockKey> reset_visible(const std::function<bool(BlockKey)>& selected);

  // Keys of the blocks visible in the last processed frame, sorted.
  std::vector<BlockKey> visible_blocks() const;

  size_t block_count() const;
  // Every block (pool and host storage), sorted by key.
  std::vector<BlockRecord> blocks() const;
  void for_each_block(const std::function<void(BlockKey, const TsdfBlock&)>& fn) const;

  // The resident model (blocks in the active pool) seen from camera-to-world
  // `pose` through `intrinsics`. Throws Error(kInvalidArgument) for invalid intrinsics.
  RaycastImage raycast(const Pose& pose, const Intrinsics& intrinsics) const;

  // Pose of the last frame that was integrated (initial_pose before any).
  Pose last_pose() const;
  PipelineStats stats() const;

 private:
  class Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace slamcast::fusion
