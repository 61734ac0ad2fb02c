#pragma once
// The compute backend behind FusionPipeline. The pipeline (pipeline.cpp) owns the
// decisions — which slots, when to swap, what to queue — and the tables; a
// backend owns the active pool, its per-slot metadata and the per-frame images
// and runs the per-element functions of src/common over them: CPU loops on a
// ThreadPool or CUDA kernels.

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "common/icp_loop.h"
#include "common/visibility.h"
#include "common/volume.h"
#include "slamcast/fusion/options.h"
#include "slamcast/fusion/pipeline.h"
#include "slamcast/hashing/hash_map.h"

namespace slamcast::fusion::detail {

using BlockMap = hashing::HashMap<BlockKey, uint32_t>;

// The blocks in the truncation band of the current frame, by where they are.
struct VisibleSummary {
  uint32_t visible = 0;
  uint32_t resident = 0;  // in the pool
  uint32_t fresh = 0;     // not in the map: new blocks
  uint32_t on_host = 0;   // in host storage: to be swapped in
};

struct SlotBlock {
  BlockKey key;
  uint32_t slot = 0;
  bool dirty = false;  // changed since it was last extracted
};

struct HostBlockRef {
  BlockKey key;
  uint32_t host_index = 0;
};

// One frame's ICP loop against the last reference raycast.
struct TrackRequest {
  Pose initial;  // the loop's first estimate
  IcpLoopOptions loop;
};

struct TrackOutcome {
  uint32_t reference_pixels = 0;  // raycast pixels with a point and a normal
  uint32_t valid_pixels = 0;      // depth pixels of the frame within the depth range
  IcpLoopState loop;
  // Sums of the finest level at the final estimate (zero when the loop did not start).
  double quality[kIcpSums] = {};
  double raycast_ms = 0;  // of the reference raycast (device time on CUDA)
  double icp_ms = 0;      // of the pyramid and the loop (device time on CUDA)
};

class Backend {
 public:
  virtual ~Backend() = default;

  virtual size_t pool_bytes() const = 0;
  // Slots ever used (all slots at or above it are free).
  virtual uint32_t slot_high_water() const = 0;

  // Depth (metres, 0 = invalid; the backend applies the depth range) and colour
  // (or nullptr) of the frame. The colour stays valid until process() returns
  // (a backend may read it in place); the depth may be reused once this returns.
  virtual void upload_frame(const float* depth, const Rgb8* color, const Intrinsics& intrinsics) = 0;

  // Tracking a frame, first half: raycasts the model at the reference pose,
  // bounded by the blocks visible in the last integrated frame, into the
  // reference maps. Called before the frame's upload_frame(): on CUDA the
  // frame's copy then overlaps the raycast.
  virtual void raycast_reference(const Pose& reference_pose, const Intrinsics& intrinsics) = 0;
  // Second half: the whole ICP loop of the uploaded frame against the maps of
  // the last raycast_reference() (common/icp_loop.h).
  virtual TrackOutcome track(const TrackRequest& request, const Intrinsics& intrinsics) = 0;

  // Times the calling threads waited for the device (CUDA: stream or event
  // synchronisations), since construction; 0 on the CPU.
  virtual uint64_t host_waits() const = 0;

  // Allocation, integration and swapping run with the pipeline's storage lock.
  // The blocks in the band of the uploaded frame at `pose`; marks the resident
  // ones seen in `frame`.
  virtual VisibleSummary collect_visible(const Pose& pose, uint32_t frame) = 0;
  // Visible blocks in host storage (of the last collect_visible).
  virtual std::vector<HostBlockRef> swap_in_list() = 0;
  // Gives the fresh visible blocks (in the order of the visible list) and the
  // swap-in blocks (in swap_in_list() order) their slots: inserts or re-points
  // their map entries, initialises or fills the slots. The map has room.
  // swap_data[j] is swap-in block j's voxels in host storage, read during the
  // call only (so the pipeline may release them after it).
  virtual void place_blocks(std::span<const uint32_t> fresh_slots, std::span<const uint32_t> swap_slots,
                            std::span<const TsdfBlock* const> swap_data, std::span<const uint8_t> swap_dirty,
                            uint32_t frame) = 0;
  // Forgets the visible list of a frame that will not be integrated.
  virtual void discard_visible() = 0;
  // CUDA: asynchronous, finished by the swap_out_candidates() that follows.
  virtual void integrate(const Pose& pose) = 0;
  // Milliseconds of the last integrate() (device time on CUDA, after the wait
  // that finished it).
  virtual double integration_ms() = 0;

  // Resident blocks outside `frustum` for at least `frames` frames; marks the
  // others seen in `frame`.
  virtual std::vector<SlotBlock> swap_out_candidates(const ViewFrustum& frustum, uint32_t frame, uint32_t frames) = 0;
  // Up to `count` resident blocks not visible in `frame`, least recently seen first.
  virtual std::vector<SlotBlock> eviction_candidates(uint32_t count, uint32_t frame) = 0;
  // The visible blocks of the last integrated frame.
  virtual std::vector<SlotBlock> visible_blocks() = 0;
  virtual std::vector<SlotBlock> dirty_resident() = 0;

  // Any thread (with the storage lock): copies slot i's voxels to *out[i]
  // (swap-out writes them straight into host storage).
  virtual void read_blocks(std::span<const uint32_t> slots, std::span<TsdfBlock* const> out) = 0;
  // The same into consecutive blocks.
  void read_blocks(std::span<const uint32_t> slots, TsdfBlock* out) {
    std::vector<TsdfBlock*> to(slots.size());
    for (size_t i = 0; i < to.size(); ++i) to[i] = out + i;
    read_blocks(slots, to);
  }
  virtual void clear_dirty(std::span<const uint32_t> slots) = 0;
  // The slots hold no block any more (swapped out or deleted).
  virtual void release_slots(std::span<const uint32_t> slots) = 0;
  // Swap-out, after the voxels were read: the blocks' map entries take their
  // host storage values (host_value()) and their slots are released. CUDA: on
  // the backend's stream, without a wait.
  virtual void move_to_host(std::span<const SlotBlock> blocks, std::span<const uint32_t> host_values) = 0;
  // Waits for map updates still running on the device (the pipeline calls it
  // before its own calls on the map) and throws Error(kInternal) if one failed.
  virtual void finish_map_updates() = 0;
  // The visible blocks were deleted (scene reset).
  virtual void forget_visible() = 0;
  // Some of them were (a reset of a region): the visible list becomes `kept`, resident
  // blocks of the list in its order.
  virtual void keep_visible(std::span<const SlotBlock> kept) = 0;

  // Preview: the resident blocks in view bound the rays.
  virtual void raycast_image(const Pose& pose, const Intrinsics& intrinsics, RaycastImage& out) = 0;
};

std::unique_ptr<Backend> make_cpu_backend(const FusionOptions& options, BlockMap& map);
#if SLAMCAST_WITH_CUDA
std::unique_ptr<Backend> make_cuda_backend(const FusionOptions& options, BlockMap& map);
// Makes `device` current on the calling thread (the tables are created there).
void select_cuda_device(int device);
#endif

}  // namespace slamcast::fusion::detail
