// FusionPipeline: the per-frame sequence of paper section 4.1 and the rules for
// slots, swapping and queueing; the backends do the per-element work.
//
// Locking: storage_mutex_ guards everything that moves or changes blocks (block
// map updates, pool slots, host storage, integration) and every read of block
// voxels by other threads (extraction, block listing). Tracking (reference
// raycast and ICP) only reads, and only the owner thread writes, so it runs
// without the lock. Queueing into the stream set and taking keys out of it both
// hold the lock too (a key and its dirty flag change together); stream_set_size()
// reads the concurrent set without it.

#include "slamcast/fusion/pipeline.h"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <mutex>
#include <string>

#include "backend.h"
#include "host_storage.h"
#include "slamcast/core/error.h"
#include "slamcast/core/timer.h"
#include "slamcast/fusion/stream_ema.h"
#include "slamcast/hashing/hash_set.h"

namespace slamcast::fusion {

std::string_view to_string(TrackingState state) {
  switch (state) {
    case TrackingState::kGiven: return "given";
    case TrackingState::kInitial: return "initial";
    case TrackingState::kTracked: return "tracked";
    case TrackingState::kLost: return "lost";
  }
  return "unknown";
}

namespace {

using detail::BlockMap;
using detail::HostBlockRef;
using detail::SlotBlock;
using StreamSet = hashing::HashSet<BlockKey>;

// Throws Error(kUnavailable) unless the backend can run here; makes the CUDA
// device current, so that the tables are created on it.
void require_backend(const FusionOptions& options) {
  if (options.backend == Backend::kCpu) return;
#if SLAMCAST_WITH_CUDA
  if (!cuda_available()) throw_error(ErrorCode::kUnavailable, "fusion: no CUDA device is available");
  if (options.cuda_device >= cuda_device_count()) {
    throw_error(ErrorCode::kInvalidArgument, "fusion: cuda_device " + std::to_string(options.cuda_device) +
                                                 " does not exist (" + std::to_string(cuda_device_count()) +
                                                 " devices)");
  }
  detail::select_cuda_device(options.cuda_device);
#else
  throw_error(ErrorCode::kUnavailable, "fusion: this build has no CUDA backend");
#endif
}

std::unique_ptr<detail::Backend> make_backend(const FusionOptions& options, BlockMap& map) {
#if SLAMCAST_WITH_CUDA
  if (options.backend == Backend::kCuda) return detail::make_cuda_backend(options, map);
#endif
  return detail::make_cpu_backend(options, map);
}

hashing::TableOptions table_options(Backend backend, size_t capacity) {
  hashing::TableOptions t;
  t.capacity = capacity;
  t.backend = backend;
  return t;
}

bool finite_pose(const Pose& p) {
  for (float v : p.rotation.m) {
    if (!std::isfinite(v)) return false;
  }
  return std::isfinite(p.translation.x) && std::isfinite(p.translation.y) && std::isfinite(p.translation.z);
}

Eigen::Matrix3d to_eigen(const Mat3f& m) {
  Eigen::Matrix3d r;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) r(i, j) = m(i, j);
  }
  return r;
}

double rotation_angle_between(const Mat3f& a, const Mat3f& b) {
  const Eigen::Matrix3d r = to_eigen(a) * to_eigen(b).transpose();
  return Eigen::AngleAxisd(r).angle();
}

}  // namespace

class FusionPipeline::Impl {
 public:
  explicit Impl(const FusionOptions& options)
      : options_((options.validate(), require_backend(options), options)),
        map_(table_options(options.backend, 4096)),
        // The stream set lives in host memory with either backend: no kernel
        // reads it, and every key that enters or leaves it comes from or goes
        // to the host (swap-out lists, prefetch's visible list, extraction), so
        // on the device each of those calls was a copy, a kernel and a wait.
        stream_set_(table_options(Backend::kCpu, 1024)),
        backend_(make_backend(options, map_)),
        host_(options.host_reserve_blocks),
        prefetch_(options.prefetch_threshold, options.prefetch_interval, options.ema_tau),
        last_pose_(options.initial_pose),
        previous_pose_(options.initial_pose) {
    // Lowest slots first (they are popped from the back), so the used slots
    // stay below a compact high-water mark.
    free_slots_.resize(options.pool_blocks);
    for (uint32_t i = 0; i < options.pool_blocks; ++i) free_slots_[i] = options.pool_blocks - 1 - i;
  }

  const FusionOptions& options() const { return options_; }

  FrameResult process(const dataset::Frame& frame, std::optional<Pose> given_pose) {
    const Stopwatch total;
    validate_frame(frame, given_pose);
    FrameResult result;
    result.frame_number = frame_number_++;

    const uint64_t waits = backend_->host_waits() + table_calls_.load();
    const bool tracks = !given_pose && have_model_ && !reference_reset_;
    // The reference raycast goes first: on CUDA the frame's copy overlaps it.
    if (tracks) backend_->raycast_reference(last_pose_, frame.intrinsics);
    Stopwatch stage;
    upload(frame);
    result.timings.upload_ms = stage.elapsed_ms();

    Pose pose;
    if (given_pose) {
      pose = *given_pose;
      result.tracking = TrackingState::kGiven;
    } else if (!tracks) {
      pose = last_pose_;
      result.tracking = TrackingState::kInitial;
    } else {
      result.tracking = track(frame.intrinsics, pose, result);
    }
    ++stats_frames_;
    if (result.tracking == TrackingState::kLost) {
      ++stats_lost_;
      previous_pose_ = last_pose_;  // no motion known any more
      result.pose = last_pose_;
      finish_frame(frame.timestamp, result, total, waits);
      return result;
    }
    result.pose = pose;

    {
      std::lock_guard lock(storage_mutex_);
      stage.reset();
      const bool allocated = allocate(pose, result);
      result.timings.allocation_ms = stage.elapsed_ms();
      if (allocated) {
        // On CUDA the swap-out selection's wait finishes the integration: the
        // backend reports the integration's own time, swap-out gets the rest.
        stage.reset();
        backend_->integrate(pose);
        const detail::ViewFrustum frustum = detail::ViewFrustum::make(
            pose, frame.intrinsics, options_.min_depth, options_.max_depth + options_.truncation);
        result.swapped_out = swap_out(backend_->swap_out_candidates(frustum, frame_counter_, options_.swap_out_frames));
        const double elapsed = stage.elapsed_ms();
        result.timings.integration_ms = std::min(backend_->integration_ms(), elapsed);
        result.timings.swap_out_ms = elapsed - result.timings.integration_ms;
      }
      ++frame_counter_;
    }
    if (result.integrated) {
      previous_pose_ = have_model_ && !reference_reset_ ? last_pose_ : pose;
      last_pose_ = pose;
      have_model_ = true;
      reference_reset_ = false;
      ++stats_integrated_;
    }
    finish_frame(frame.timestamp, result, total, waits);
    return result;
  }

  size_t stream_set_size() const { return queued_.load(); }

  size_t extract_package(size_t max_blocks, Package& out) {
    out.keys.clear();
    out.blocks.clear();
    if (max_blocks == 0) return 0;
    // Keys leave the stream set and their dirty flags clear under the storage
    // lock, the lock that queueing holds: otherwise a block taken out here could
    // be queued again (still dirty) before its flag clears, and sent twice.
    std::lock_guard lock(storage_mutex_);
    const std::vector<BlockKey> keys = stream_set_.extract(max_blocks);
    queued_ -= keys.size();
    if (keys.empty()) return 0;
    backend_->finish_map_updates();
    const hashing::FindResult<uint32_t> found = map_.find(keys);
    std::vector<uint32_t> slots;
    std::vector<size_t> host;
    for (size_t i = 0; i < keys.size(); ++i) {
      if (found.status[i] != hashing::Status::kFound) continue;  // deleted by a reset meanwhile
      if (detail::on_host(found.values[i])) {
        host.push_back(i);
      } else {
        out.keys.push_back(keys[i]);
        slots.push_back(found.values[i]);
      }
    }
    out.blocks.resize(slots.size() + host.size());
    backend_->read_blocks(slots, out.blocks.data());
    backend_->clear_dirty(slots);
    for (size_t j = 0; j < host.size(); ++j) {
      out.keys.push_back(keys[host[j]]);
      out.blocks[slots.size() + j] = host_.at(detail::host_index(found.values[host[j]]));
    }
    stats_extracted_ += out.keys.size();
    return out.keys.size();
  }

  size_t finish() {
    std::lock_guard lock(storage_mutex_);
    queue(backend_->dirty_resident());
    return queued_.load();
  }

  size_t queue_all_blocks() {
    // Under the storage lock, like all queueing: a host block is dirty exactly while it
    // waits in the stream set, and a resident one's flag clears when it is extracted.
    // The size is counted from the insert's results, as everywhere (no device read).
    std::lock_guard lock(storage_mutex_);
    backend_->finish_map_updates();
    count_table_call();
    const std::vector<BlockKey> keys = map_.keys();
    if (keys.empty()) return queued_.load();
    size_t inserted = 0;
    for (hashing::Status s : stream_set_.insert(keys)) inserted += s == hashing::Status::kInserted;
    queued_ += inserted;
    return queued_.load();
  }

  // `selected` empty: every visible block.
  std::vector<BlockKey> reset_visible(const std::function<bool(BlockKey)>& selected) {
    std::lock_guard lock(storage_mutex_);
    const std::vector<SlotBlock> visible = backend_->visible_blocks();
    std::vector<BlockKey> keys;
    std::vector<uint32_t> slots;
    std::vector<SlotBlock> kept;
    for (const SlotBlock& b : visible) {
      if (selected && !selected(b.key)) {
        kept.push_back(b);
        continue;
      }
      keys.push_back(b.key);
      slots.push_back(b.slot);
    }
    if (keys.empty() && !visible.empty()) return keys;  // none selected: nothing changes
    backend_->finish_map_updates();
    map_.erase(keys);
    blocks_ -= keys.size();
    // Backends insert through views, which never reuse erased slots: give them back.
    map_.reclaim_erased();
    size_t unqueued = 0;
    for (hashing::Status s : stream_set_.erase(keys)) unqueued += s == hashing::Status::kErased;
    queued_ -= unqueued;
    backend_->release_slots(slots);
    free_slots_.insert(free_slots_.end(), slots.begin(), slots.end());
    if (kept.empty()) {
      backend_->forget_visible();
      // The next frame has no model in view to track against.
      reference_reset_ = true;
    } else {
      // Tracking goes on against the blocks in view that stay.
      backend_->keep_visible(kept);
    }
    std::sort(keys.begin(), keys.end());
    return keys;
  }

  std::vector<BlockKey> visible_blocks() const {
    std::lock_guard lock(storage_mutex_);
    std::vector<BlockKey> keys;
    for (const SlotBlock& b : backend_->visible_blocks()) keys.push_back(b.key);
    std::sort(keys.begin(), keys.end());
    return keys;
  }

  size_t block_count() const { return map_.size(); }

  void for_each_block(const std::function<void(BlockKey, const TsdfBlock&)>& fn) const {
    std::lock_guard lock(storage_mutex_);
    backend_->finish_map_updates();
    std::vector<std::pair<BlockKey, uint32_t>> items = map_.items();
    std::sort(items.begin(), items.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    constexpr size_t kBatch = 256;
    std::vector<TsdfBlock> batch(kBatch);
    for (size_t i = 0; i < items.size(); i += kBatch) {
      const size_t n = std::min(kBatch, items.size() - i);
      std::vector<uint32_t> slots;
      for (size_t j = 0; j < n; ++j) {
        if (!detail::on_host(items[i + j].second)) slots.push_back(items[i + j].second);
      }
      backend_->read_blocks(slots, batch.data());
      size_t next_device = 0;
      for (size_t j = 0; j < n; ++j) {
        const auto& [key, value] = items[i + j];
        fn(key, detail::on_host(value) ? host_.at(detail::host_index(value)) : batch[next_device++]);
      }
    }
  }

  RaycastImage raycast(const Pose& pose, const Intrinsics& intrinsics) const {
    require(intrinsics.valid(), ErrorCode::kInvalidArgument, "raycast: invalid intrinsics");
    require(finite_pose(pose), ErrorCode::kInvalidArgument, "raycast: the pose is not finite");
    std::lock_guard lock(storage_mutex_);
    RaycastImage out;
    backend_->raycast_image(pose, intrinsics, out);
    return out;
  }

  Pose last_pose() const { return last_pose_; }

  PipelineStats stats() const {
    std::lock_guard lock(storage_mutex_);
    PipelineStats s;
    s.frames = stats_frames_;
    s.integrated_frames = stats_integrated_;
    s.lost_frames = stats_lost_;
    s.exhausted_frames = stats_exhausted_;
    s.blocks = map_.size();
    s.resident_blocks = options_.pool_blocks - free_slots_.size();
    s.host_blocks = host_.size();
    s.swapped_out = stats_swapped_out_;
    s.swapped_in = stats_swapped_in_;
    s.extracted = stats_extracted_;
    s.pool_bytes = backend_->pool_bytes();
    s.host_storage_bytes = host_.bytes();
    s.host_chunks_on_demand = host_.chunks_on_demand();
    s.index_bytes = map_.memory_bytes() + stream_set_.memory_bytes();
    return s;
  }

 private:
  void validate_frame(const dataset::Frame& frame, const std::optional<Pose>& given_pose) const {
    const Intrinsics& k = frame.intrinsics;
    require(k.valid(), ErrorCode::kInvalidArgument, "fusion: the frame has invalid intrinsics");
    require(!frame.depth.empty(), ErrorCode::kInvalidArgument, "fusion: the frame has no depth image");
    if (frame.depth.width() != k.width || frame.depth.height() != k.height) {
      throw_error(ErrorCode::kInvalidArgument,
                  "fusion: depth image " + std::to_string(frame.depth.width()) + "x" +
                      std::to_string(frame.depth.height()) + " does not match the intrinsics " +
                      std::to_string(k.width) + "x" + std::to_string(k.height));
    }
    if (frame.has_color() && (frame.color.width() != k.width || frame.color.height() != k.height)) {
      throw_error(ErrorCode::kInvalidArgument, "fusion: the colour image is not the size of the depth image");
    }
    require(!given_pose || finite_pose(*given_pose), ErrorCode::kInvalidArgument, "fusion: the given pose is not finite");
  }

  void upload(const dataset::Frame& frame) {
    backend_->upload_frame(frame.depth.data(), frame.has_color() ? frame.color.data() : nullptr, frame.intrinsics);
  }

  // The ICP loop runs in the backend (on CUDA without a wait per step), against
  // the reference raycast issued before the upload; the rules for a lost frame
  // are applied here.
  TrackingState track(const Intrinsics& k, Pose& pose, FrameResult& result) {
    const TrackingOptions& t = options_.tracking;
    detail::TrackRequest request;
    // Constant velocity: start where the last motion would take the camera.
    request.initial = last_pose_ * (previous_pose_.inverse() * last_pose_);
    for (int l = 0; l < detail::kPyramidLevels; ++l) {
      request.loop.iterations[l] = t.iterations[l];
      request.loop.max_distance[l] = t.max_pair_distance[l];
    }
    request.loop.min_normal_dot = std::cos(t.max_normal_angle_deg * static_cast<float>(M_PI) / 180.0f);
    request.loop.min_rotation_step = t.min_rotation_step;
    request.loop.min_translation_step = t.min_translation_step;
    const detail::TrackOutcome out = backend_->track(request, k);
    result.timings.raycast_ms = out.raycast_ms;
    result.timings.icp_ms = out.icp_ms;
    if (out.loop.not_started) return TrackingState::kLost;
    const Pose& estimate = out.loop.estimate;
    const double pairs = out.quality[28];
    result.icp.iterations = out.loop.iterations;
    result.icp.inliers = static_cast<uint32_t>(pairs);
    result.icp.inlier_ratio = static_cast<float>(pairs / out.valid_pixels);
    result.icp.residual = pairs > 0 ? static_cast<float>(std::sqrt(out.quality[27] / pairs)) : 0.0f;
    const bool jumped = norm(estimate.translation - last_pose_.translation) > t.max_translation_jump ||
                        rotation_angle_between(estimate.rotation, last_pose_.rotation) >
                            t.max_rotation_jump_deg * M_PI / 180.0;
    if (out.loop.failed || !finite_pose(estimate) || result.icp.inlier_ratio < t.min_inlier_ratio ||
        result.icp.residual > t.max_residual || jumped) {
      return TrackingState::kLost;
    }
    pose = estimate;
    return TrackingState::kTracked;
  }

  // Gives every visible block a slot (new blocks, swap-ins); false when the pool
  // cannot hold the frame's blocks (nothing changed then).
  bool allocate(const Pose& pose, FrameResult& result) {
    const detail::VisibleSummary v = backend_->collect_visible(pose, frame_counter_);
    result.visible_blocks = v.visible;
    const uint32_t needed = v.fresh + v.on_host;
    if (needed > free_slots_.size()) {
      const size_t resident = options_.pool_blocks - free_slots_.size();
      const size_t evictable = resident - v.resident;
      if (needed > free_slots_.size() + evictable) {
        backend_->discard_visible();
        result.pool_exhausted = true;
        ++stats_exhausted_;
        return false;
      }
      swap_out(backend_->eviction_candidates(needed - static_cast<uint32_t>(free_slots_.size()), frame_counter_));
    }
    // Room for the new blocks (the placement inserts through views, which do not
    // grow the map), grown geometrically: a rehash is a rebuild on the device.
    // blocks_ is the map's size without asking the device.
    const size_t needed_entries = blocks_ + v.fresh;
    if (needed_entries > map_.capacity() * 4 / 5) {
      backend_->finish_map_updates();  // a rehash replaces the table under running kernels otherwise
      count_table_call();
      map_.reserve(2 * needed_entries);
    }
    blocks_ += v.fresh;
    std::vector<uint32_t> fresh_slots(v.fresh), swap_slots(v.on_host);
    for (uint32_t& s : fresh_slots) s = pop_slot();
    for (uint32_t& s : swap_slots) s = pop_slot();
    // The swap-ins are read where they lie in host storage, which frees them
    // once the placement has them.
    std::vector<const TsdfBlock*> swap_data;
    std::vector<uint8_t> swap_dirty;
    std::vector<HostBlockRef> refs;
    if (v.on_host > 0) {
      refs = backend_->swap_in_list();
      std::vector<BlockKey> keys;
      swap_data.resize(refs.size());
      for (size_t i = 0; i < refs.size(); ++i) {
        keys.push_back(refs[i].key);
        swap_data[i] = &host_.at(refs[i].host_index);
      }
      // A block in host storage is dirty exactly while it waits in the stream
      // set (it was queued when it was swapped out, if it had changed).
      const std::vector<bool> queued = stream_set_.contains(keys);
      swap_dirty.assign(queued.begin(), queued.end());
    }
    backend_->place_blocks(fresh_slots, swap_slots, swap_data, swap_dirty, frame_counter_);
    for (const HostBlockRef& r : refs) host_.release(r.host_index);
    result.new_blocks = v.fresh;
    result.swapped_in = v.on_host;
    stats_swapped_in_ += v.on_host;
    result.integrated = true;
    return true;
  }

  void count_table_call() {
    if (options_.backend == Backend::kCuda) table_calls_.fetch_add(1, std::memory_order_relaxed);
  }

  uint32_t pop_slot() {
    const uint32_t s = free_slots_.back();
    free_slots_.pop_back();
    return s;
  }

  // Moves the blocks to host storage, re-points their map entries and queues
  // the changed ones. Returns how many moved.
  uint32_t swap_out(const std::vector<SlotBlock>& blocks) {
    if (blocks.empty()) return 0;
    std::vector<uint32_t> slots(blocks.size());
    for (size_t i = 0; i < blocks.size(); ++i) slots[i] = blocks[i].slot;
    // Straight into host storage: no copy of the voxels in between.
    std::vector<uint32_t> indices(blocks.size()), values(blocks.size());
    std::vector<TsdfBlock*> destinations(blocks.size());
    for (size_t i = 0; i < blocks.size(); ++i) {
      indices[i] = host_.acquire();
      values[i] = detail::host_value(indices[i]);
      destinations[i] = &host_.at(indices[i]);
    }
    try {
      backend_->read_blocks(slots, destinations);
    } catch (...) {
      for (uint32_t index : indices) host_.release(index);
      throw;
    }
    backend_->move_to_host(blocks, values);
    free_slots_.insert(free_slots_.end(), slots.begin(), slots.end());
    queue(blocks);
    stats_swapped_out_ += blocks.size();
    return static_cast<uint32_t>(blocks.size());
  }

  // Inserts the dirty ones into the stream set (a key already waiting there stays once).
  void queue(const std::vector<SlotBlock>& blocks) {
    std::vector<BlockKey> keys;
    for (const SlotBlock& b : blocks) {
      if (b.dirty) keys.push_back(b.key);
    }
    if (keys.empty()) return;
    size_t inserted = 0;
    for (hashing::Status s : stream_set_.insert(keys)) inserted += s == hashing::Status::kInserted;
    queued_ += inserted;
  }

  void finish_frame(double timestamp, FrameResult& result, const Stopwatch& total, uint64_t waits_before) {
    Stopwatch stage;
    if (prefetch_.update(timestamp, static_cast<double>(queued_.load()))) {
      std::lock_guard lock(storage_mutex_);
      queue(backend_->visible_blocks());
      result.prefetched = true;
    }
    result.stream_set_ema = prefetch_.ema();
    result.timings.swap_out_ms += stage.elapsed_ms();
    result.timings.total_ms = total.elapsed_ms();
    result.host_waits = static_cast<uint32_t>(backend_->host_waits() + table_calls_.load() - waits_before);
  }

  const FusionOptions options_;
  BlockMap map_;
  StreamSet stream_set_;
  std::unique_ptr<detail::Backend> backend_;
  detail::HostStorage host_;
  std::vector<uint32_t> free_slots_;  // stack, top at the back
  size_t blocks_ = 0;                 // entries of map_ (with the storage lock)
  // Keys in stream_set_, from the results of the calls that change it (all with
  // the storage lock): stream_set_size() reads it without the lock.
  std::atomic<size_t> queued_{0};
  // Host calls on the block map of a CUDA pipeline, each of which waits for the
  // device (FrameResult::host_waits).
  std::atomic<uint64_t> table_calls_{0};
  mutable std::mutex storage_mutex_;
  PrefetchRule prefetch_;

  Pose last_pose_;
  Pose previous_pose_;  // the integrated pose before last_pose_
  bool have_model_ = false;
  bool reference_reset_ = false;
  int64_t frame_number_ = 0;
  uint32_t frame_counter_ = 0;  // frames that reached allocation (slot ages count these)

  // Read by stats() from any thread.
  std::atomic<uint64_t> stats_frames_{0}, stats_integrated_{0}, stats_lost_{0}, stats_exhausted_{0};
  std::atomic<uint64_t> stats_swapped_out_{0}, stats_swapped_in_{0}, stats_extracted_{0};
};

FusionPipeline::FusionPipeline(const FusionOptions& options) : impl_(std::make_unique<Impl>(options)) {}
FusionPipeline::~FusionPipeline() = default;

const FusionOptions& FusionPipeline::options() const { return impl_->options(); }
FrameResult FusionPipeline::process(const dataset::Frame& frame, std::optional<Pose> given_pose) {
  return impl_->process(frame, given_pose);
}
size_t FusionPipeline::stream_set_size() const { return impl_->stream_set_size(); }
Package FusionPipeline::extract_package(size_t max_blocks) {
  Package p;
  impl_->extract_package(max_blocks, p);
  return p;
}
size_t FusionPipeline::extract_package(size_t max_blocks, Package& out) { return impl_->extract_package(max_blocks, out); }
size_t FusionPipeline::finish() { return impl_->finish(); }
size_t FusionPipeline::queue_all_blocks() { return impl_->queue_all_blocks(); }
std::vector<BlockKey> FusionPipeline::reset_visible() { return impl_->reset_visible({}); }
std::vector<BlockKey> FusionPipeline::reset_visible(const std::function<bool(BlockKey)>& selected) {
  return impl_->reset_visible(selected);
}
std::vector<BlockKey> FusionPipeline::visible_blocks() const { return impl_->visible_blocks(); }
size_t FusionPipeline::block_count() const { return impl_->block_count(); }
std::vector<BlockRecord> FusionPipeline::blocks() const {
  std::vector<BlockRecord> out;
  impl_->for_each_block([&](BlockKey key, const TsdfBlock& block) { out.push_back({key, block}); });
  return out;
}
void FusionPipeline::for_each_block(const std::function<void(BlockKey, const TsdfBlock&)>& fn) const {
  impl_->for_each_block(fn);
}
RaycastImage FusionPipeline::raycast(const Pose& pose, const Intrinsics& intrinsics) const {
  return impl_->raycast(pose, intrinsics);
}
Pose FusionPipeline::last_pose() const { return impl_->last_pose(); }
PipelineStats FusionPipeline::stats() const { return impl_->stats(); }

}  // namespace slamcast::fusion
