// The CPU backend: the per-element functions of src/common in loops on a
// slamcast::ThreadPool, over a pool in host memory whose pages are touched only
// as slots are used.

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <vector>

#include "backend.h"
#include "common/allocation.h"
#include "common/integration.h"
#include "common/raycast.h"
#include "slamcast/core/error.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/core/timer.h"

// Hot loops are compiled twice, for x86-64-v3 (AVX2) and the baseline, and the
// loader picks one. No FMA contraction either way (-ffp-contract=off).
#if defined(__x86_64__) && !defined(__SANITIZE_THREAD__) && !defined(__SANITIZE_ADDRESS__)
#define SLAMCAST_CPU_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define SLAMCAST_CPU_CLONES
#endif

namespace slamcast::fusion::detail {
namespace {

// A small open-addressing set of keys with generation stamps (reset is O(1)):
// each worker drops the many repeats of a block among neighbouring pixels before
// touching shared state.
class KeyFilter {
 public:
  void reset() {
    if (++generation_ == 0) {
      std::fill(stamps_.begin(), stamps_.end(), 0u);
      generation_ = 1;
    }
    size_ = 0;
  }
  // True the first time `key` is offered since reset().
  bool insert(uint64_t key) {
    if ((size_ + 1) * 2 > stamps_.size()) grow();
    const size_t mask = stamps_.size() - 1;
    for (size_t i = hash(key) & mask;; i = (i + 1) & mask) {
      if (stamps_[i] != generation_) {
        stamps_[i] = generation_;
        keys_[i] = key;
        ++size_;
        return true;
      }
      if (keys_[i] == key) return false;
    }
  }

 private:
  static size_t hash(uint64_t k) { return static_cast<size_t>(MixHash{}(k)); }
  void grow() {
    std::vector<uint64_t> old_keys;
    std::vector<uint32_t> old_stamps;
    old_keys.swap(keys_);
    old_stamps.swap(stamps_);
    const size_t n = std::max<size_t>(4096, old_stamps.size() * 2);
    keys_.assign(n, 0);
    stamps_.assign(n, 0);
    const uint32_t old_generation = generation_;
    generation_ = 1;
    size_ = 0;
    for (size_t i = 0; i < old_stamps.size(); ++i) {
      if (old_stamps[i] == old_generation) insert(old_keys[i]);
    }
  }

  std::vector<uint64_t> keys_;
  std::vector<uint32_t> stamps_;
  uint32_t generation_ = 1;
  size_t size_ = 0;
};

// The blocks of the previous pixel of a row (and of the current one so far).
class RecentKeys {
 public:
  static constexpr int kMax = 16;
  void next_pixel() {
    std::swap(previous_, current_);
    previous_count_ = current_count_;
    current_count_ = 0;
  }
  // False when the previous pixel marked `key` too.
  bool add(uint64_t key) {
    if (current_count_ < kMax) current_[current_count_++] = key;
    for (int i = 0; i < previous_count_; ++i) {
      if (previous_[i] == key) return false;
    }
    return true;
  }

 private:
  uint64_t a_[kMax], b_[kMax];
  uint64_t* previous_ = a_;
  uint64_t* current_ = b_;
  int previous_count_ = 0;
  int current_count_ = 0;
};

struct FreeDeleter {
  void operator()(void* p) const { std::free(p); }
};

// One block: per row of 8 voxels first the measurements (a loop the compiler
// vectorises, with gathers on AVX2), then the updates of the voxels that have one.
SLAMCAST_CPU_CLONES bool integrate_block(TsdfBlock& block, const BlockCoord& coord, const IntegrationInputs& in) {
  const BlockFrame f = block_frame(coord, in.world_to_camera, in.volume.voxel_size);
  bool changed = false;
  for (int z = 0; z < kBlockSide; ++z) {
    for (int y = 0; y < kBlockSide; ++y) {
      const Vec3f row = row_point(f, y, z);
      int pixel[kBlockSide];
      float sdf[kBlockSide];
#pragma omp simd
      for (int x = 0; x < kBlockSide; ++x) pixel[x] = voxel_measurement(voxel_point(f, row, x), in, &sdf[x]);
      TsdfVoxel* voxels = &block.voxels[voxel_index(0, y, z)];
      for (int x = 0; x < kBlockSide; ++x) {
        if (pixel[x] >= 0) {
          changed |= update_voxel(voxels[x], sdf[x], in.color ? in.color + pixel[x] : nullptr, in.volume);
        }
      }
    }
  }
  return changed;
}

// Splits [0, n) into about 4 parts per thread for loops that collect per part.
size_t part_count(ThreadPool& pool, size_t n, size_t min_per_part) {
  return std::max<size_t>(1, std::min(pool.concurrency() * 4, n / std::max<size_t>(1, min_per_part)));
}

class CpuBackend final : public Backend {
 public:
  CpuBackend(const FusionOptions& options, BlockMap& map)
      : options_(options),
        volume_(VolumeParams::make(options.voxel_size, options.truncation, options.max_weight, options.min_depth,
                                   options.max_depth)),
        map_(map),
        pool_(options.thread_pool ? *options.thread_pool : ThreadPool::shared()),
        capacity_(options.pool_blocks) {
    void* memory = std::malloc(static_cast<size_t>(capacity_) * sizeof(TsdfBlock));
    if (!memory) throw_error(ErrorCode::kResourceExhausted, "fusion: cannot reserve the voxel block pool");
    blocks_.reset(memory);
  }

  size_t pool_bytes() const override { return static_cast<size_t>(capacity_) * sizeof(TsdfBlock); }
  uint32_t slot_high_water() const override { return static_cast<uint32_t>(slot_key_.size()); }

  // The depth is range-filtered into the backend's own image; the colour is
  // read in place (valid during process()); the pyramid is built on demand.
  void upload_frame(const float* depth, const Rgb8* color, const Intrinsics& k) override {
    intrinsics_ = k;
    const size_t n = static_cast<size_t>(k.width) * static_cast<size_t>(k.height);
    depth0_.resize(n);
    uint32_t valid = 0;
    for (size_t i = 0; i < n; ++i) {
      const float d = depth_in_range(depth[i], volume_);
      depth0_[i] = d;
      valid += d > 0.0f ? 1u : 0u;
    }
    valid_pixels_ = valid;
    color_ = color;
    pyramid_ready_ = false;
  }

  // --- tracking -------------------------------------------------------------

  void raycast_reference(const Pose& reference_pose, const Intrinsics& k) override {
    const Stopwatch raycast;
    reference_pixels_ = cast_reference(reference_pose, k);
    reference_raycast_ms_ = raycast.elapsed_ms();
  }

  TrackOutcome track(const TrackRequest& request, const Intrinsics& k) override {
    const Stopwatch icp;
    TrackOutcome out;
    out.reference_pixels = reference_pixels_;
    out.raycast_ms = reference_raycast_ms_;
    out.valid_pixels = valid_pixels_;
    IcpLoopState& s = out.loop;
    s = icp_loop_start(request.initial, out.reference_pixels, out.valid_pixels, k.width, k.height);
    if (s.not_started) return out;  // icp_ms 0: no loop ran
    build_pyramid();
    double sums[kIcpSums];
    for (int level = kPyramidLevels - 1; level >= 0; --level) {
      for (int it = 0; it < request.loop.iterations[level] && icp_level_active(s, level); ++it) {
        icp_sums(request.loop, level, s.estimate, sums);
        icp_iterate(s, sums, level, request.loop);
      }
    }
    icp_sums(request.loop, 0, s.estimate, out.quality);
    out.icp_ms = icp.elapsed_ms();
    return out;
  }

  uint64_t host_waits() const override { return 0; }

  // --- allocation -----------------------------------------------------------

  VisibleSummary collect_visible(const Pose& pose, uint32_t frame) override {
    const DepthView depth = depth_view();
    const BandFrame band = BandFrame::make(pose, intrinsics_, volume_);
    const size_t rows = static_cast<size_t>(depth.height);
    const size_t parts = part_count(pool_, rows, 4);
    std::vector<std::vector<VisibleEntry>> resident(parts);
    std::vector<std::vector<std::pair<BlockKey, uint32_t>>> others(parts);
    const BlockMapView map = map_.view();
    uint32_t* last_seen = last_seen_.data();
    pool_.parallel_for(0, parts, 1, [&](size_t p0, size_t p1) {
      thread_local KeyFilter filter;
      for (size_t part = p0; part < p1; ++part) {
        filter.reset();
        const int y0 = static_cast<int>(rows * part / parts);
        const int y1 = static_cast<int>(rows * (part + 1) / parts);
        std::vector<VisibleEntry>& mine = resident[part];
        auto& rest = others[part];
        for (int y = y0; y < y1; ++y) {
          RecentKeys recent;
          for (int x = 0; x < depth.width; ++x) {
            recent.next_pixel();
            visit_pixel_blocks(depth, band, x, y, [&](BlockKey key) {
              // Neighbouring pixels mostly mark the same blocks: skip those cheaply.
              if (!recent.add(key.packed()) || !filter.insert(key.packed())) return;
              uint32_t value;
              if (!map.find(key, &value)) {
                rest.emplace_back(key, kNoSlot);
              } else if (on_host(value)) {
                rest.emplace_back(key, value);
              } else if (std::atomic_ref<uint32_t>(last_seen[value]).exchange(frame, std::memory_order_relaxed) !=
                         frame) {
                // The first worker to mark the slot in this frame lists it.
                mine.push_back({key, value});
              }
            });
          }
        }
      }
    });
    visible_.clear();
    for (const auto& part : resident) visible_.insert(visible_.end(), part.begin(), part.end());
    VisibleSummary summary;
    summary.resident = static_cast<uint32_t>(visible_.size());
    // Blocks not in the pool: few, merged by sorting.
    std::vector<std::pair<BlockKey, uint32_t>> rest;
    for (const auto& part : others) rest.insert(rest.end(), part.begin(), part.end());
    std::sort(rest.begin(), rest.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    rest.erase(std::unique(rest.begin(), rest.end(), [](const auto& a, const auto& b) { return a.first == b.first; }),
               rest.end());
    swap_in_.clear();
    for (const auto& [key, value] : rest) {
      if (value == kNoSlot) {
        visible_.push_back({key, kNoSlot});
        ++summary.fresh;
      }
    }
    for (const auto& [key, value] : rest) {
      if (value != kNoSlot) {
        visible_.push_back({key, kNoSlot});
        swap_in_.push_back({key, host_index(value)});
        ++summary.on_host;
      }
    }
    summary.visible = static_cast<uint32_t>(visible_.size());
    return summary;
  }

  std::vector<HostBlockRef> swap_in_list() override { return swap_in_; }

  void place_blocks(std::span<const uint32_t> fresh_slots, std::span<const uint32_t> swap_slots,
                    std::span<const TsdfBlock* const> swap_data, std::span<const uint8_t> swap_dirty,
                    uint32_t frame) override {
    const size_t first_fresh = visible_.size() - fresh_slots.size() - swap_slots.size();
    uint32_t top = 0;
    for (uint32_t s : fresh_slots) top = std::max(top, s + 1);
    for (uint32_t s : swap_slots) top = std::max(top, s + 1);
    grow_metadata(top);
    BlockMapView map = map_.view();
    const size_t n = fresh_slots.size() + swap_slots.size();
    std::atomic<bool> failed{false};
    pool_.parallel_for(0, n, 64, [&](size_t i0, size_t i1) {
      for (size_t i = i0; i < i1; ++i) {
        VisibleEntry& e = visible_[first_fresh + i];
        const bool fresh = i < fresh_slots.size();
        const size_t j = i - fresh_slots.size();
        const uint32_t slot = fresh ? fresh_slots[i] : swap_slots[j];
        const hashing::Status s = fresh ? map.insert(e.key, slot) : map.assign(e.key, slot);
        if (s != (fresh ? hashing::Status::kInserted : hashing::Status::kAssigned)) failed = true;
        blocks()[slot] = fresh ? TsdfBlock{} : *swap_data[j];
        slot_key_[slot] = e.key.packed();
        last_seen_[slot] = frame;
        dirty_[slot] = fresh ? 1 : swap_dirty[j];
        e.slot = slot;
      }
    });
    if (failed) throw_error(ErrorCode::kInternal, "fusion: a block map update failed although room was reserved");
  }

  void discard_visible() override {
    visible_.erase(std::remove_if(visible_.begin(), visible_.end(), [](const VisibleEntry& e) { return e.slot == kNoSlot; }),
                   visible_.end());
    swap_in_.clear();
  }

  void integrate(const Pose& pose) override {
    const Stopwatch watch;
    IntegrationInputs in;
    in.depth = depth_view();
    in.color = color_;
    in.intrinsics = intrinsics_;
    in.world_to_camera = pose.inverse();
    in.volume = volume_;
    pool_.parallel_for(0, visible_.size(), 4, [&](size_t i0, size_t i1) {
      for (size_t i = i0; i < i1; ++i) {
        const VisibleEntry& e = visible_[i];
        if (integrate_block(blocks()[e.slot], e.key.coord(), in)) dirty_[e.slot] = 1;
      }
    });
    integration_ms_ = watch.elapsed_ms();
  }

  double integration_ms() override { return integration_ms_; }

  // --- swapping -------------------------------------------------------------

  std::vector<SlotBlock> swap_out_candidates(const ViewFrustum& frustum, uint32_t frame, uint32_t frames) override {
    const size_t n = slot_key_.size();
    const size_t parts = part_count(pool_, n, 1024);
    std::vector<std::vector<SlotBlock>> found(parts);
    pool_.parallel_for(0, parts, 1, [&](size_t p0, size_t p1) {
      for (size_t part = p0; part < p1; ++part) {
        for (size_t s = n * part / parts; s < n * (part + 1) / parts; ++s) {
          const BlockKey key(slot_key_[s]);
          if (!key.valid()) continue;
          if (block_in_frustum(key, frustum, volume_.voxel_size)) {
            last_seen_[s] = frame;
          } else if (frame - last_seen_[s] >= frames) {
            found[part].push_back({key, static_cast<uint32_t>(s), dirty_[s] != 0});
          }
        }
      }
    });
    std::vector<SlotBlock> out;
    for (const auto& part : found) out.insert(out.end(), part.begin(), part.end());
    return out;
  }

  std::vector<SlotBlock> eviction_candidates(uint32_t count, uint32_t frame) override {
    std::vector<std::pair<uint32_t, uint32_t>> age;  // (frames since seen, slot)
    for (size_t s = 0; s < slot_key_.size(); ++s) {
      if (BlockKey(slot_key_[s]).valid() && last_seen_[s] != frame) {
        age.emplace_back(frame - last_seen_[s], static_cast<uint32_t>(s));
      }
    }
    count = std::min<uint32_t>(count, static_cast<uint32_t>(age.size()));
    std::partial_sort(age.begin(), age.begin() + count, age.end(), std::greater<>());
    std::vector<SlotBlock> out;
    for (uint32_t i = 0; i < count; ++i) {
      const uint32_t s = age[i].second;
      out.push_back({BlockKey(slot_key_[s]), s, dirty_[s] != 0});
    }
    return out;
  }

  std::vector<SlotBlock> visible_blocks() override {
    std::vector<SlotBlock> out;
    out.reserve(visible_.size());
    for (const VisibleEntry& e : visible_) out.push_back({e.key, e.slot, dirty_[e.slot] != 0});
    return out;
  }

  std::vector<SlotBlock> dirty_resident() override {
    std::vector<SlotBlock> out;
    for (size_t s = 0; s < slot_key_.size(); ++s) {
      if (BlockKey(slot_key_[s]).valid() && dirty_[s]) out.push_back({BlockKey(slot_key_[s]), static_cast<uint32_t>(s), true});
    }
    return out;
  }

  void read_blocks(std::span<const uint32_t> slots, std::span<TsdfBlock* const> out) override {
    for (size_t i = 0; i < slots.size(); ++i) *out[i] = blocks()[slots[i]];
  }
  void clear_dirty(std::span<const uint32_t> slots) override {
    for (uint32_t s : slots) dirty_[s] = 0;
  }
  void move_to_host(std::span<const SlotBlock> blocks, std::span<const uint32_t> host_values) override {
    std::vector<BlockKey> keys(blocks.size());
    std::vector<uint32_t> slots(blocks.size());
    for (size_t i = 0; i < blocks.size(); ++i) {
      keys[i] = blocks[i].key;
      slots[i] = blocks[i].slot;
    }
    for (hashing::Status s : map_.assign(keys, host_values)) {
      if (s != hashing::Status::kAssigned) throw_error(ErrorCode::kInternal, "fusion: a swapped-out block left the map");
    }
    release_slots(slots);
  }

  void finish_map_updates() override {}

  void release_slots(std::span<const uint32_t> slots) override {
    for (uint32_t s : slots) {
      slot_key_[s] = BlockKey::invalid().packed();
      dirty_[s] = 0;
    }
  }
  void forget_visible() override {
    visible_.clear();
    swap_in_.clear();
  }
  void keep_visible(std::span<const SlotBlock> kept) override {
    visible_.clear();
    for (const SlotBlock& b : kept) visible_.push_back({b.key, b.slot});
    swap_in_.clear();
  }

  // --- preview --------------------------------------------------------------

  void raycast_image(const Pose& pose, const Intrinsics& k, RaycastImage& out) override {
    std::vector<uint32_t> slots;
    for (size_t s = 0; s < slot_key_.size(); ++s) {
      if (BlockKey(slot_key_[s]).valid()) slots.push_back(static_cast<uint32_t>(s));
    }
    build_ranges(pose, k, slots);
    const size_t n = static_cast<size_t>(k.width) * static_cast<size_t>(k.height);
    std::vector<Vec3f> points(n);
    out.intrinsics = k;
    out.depth.resize(k.width, k.height, 0.0f);
    out.normal.resize(k.width, k.height, Vec3f{});
    out.color.resize(k.width, k.height, Rgb8{});
    cast_rays(pose, k, out.depth.data(), points.data(), out.color.data());
    const Pose world_to_camera = pose.inverse();
    const float max_gap = 8.0f * volume_.voxel_size;
    pool_.parallel_for(0, static_cast<size_t>(k.height), 8, [&](size_t y0, size_t y1) {
      for (size_t y = y0; y < y1; ++y) {
        for (int x = 0; x < k.width; ++x) {
          Vec3f normal;
          if (point_map_normal(points.data(), out.depth.data(), k.width, k.height, x, static_cast<int>(y),
                               pose.translation, max_gap, &normal)) {
            out.normal(x, static_cast<int>(y)) = world_to_camera.rotation * normal;
          }
        }
      }
    });
  }

 private:
  struct VisibleEntry {
    BlockKey key;
    uint32_t slot = kNoSlot;
  };

  TsdfBlock* blocks() { return static_cast<TsdfBlock*>(blocks_.get()); }

  // Raycasts the model at `pose` into the reference maps; returns the number
  // of pixels with a point and a normal.
  uint32_t cast_reference(const Pose& pose, const Intrinsics& k) {
    std::vector<uint32_t> slots;
    slots.reserve(visible_.size());
    for (const VisibleEntry& e : visible_) {
      if (e.slot != kNoSlot) slots.push_back(e.slot);
    }
    build_ranges(pose, k, slots);
    const size_t n = static_cast<size_t>(k.width) * static_cast<size_t>(k.height);
    ref_points_.resize(n);
    ref_normals_.resize(n);
    ref_depth_.assign(n, 0.0f);
    std::vector<float> hit_depth(n, 0.0f);
    cast_rays(pose, k, hit_depth.data(), ref_points_.data(), nullptr);
    // Points without a normal do not take part in ICP.
    std::atomic<uint32_t> valid{0};
    const Vec3f eye = pose.translation;
    const float max_gap = 8.0f * volume_.voxel_size;
    pool_.parallel_for(0, static_cast<size_t>(k.height), 8, [&](size_t y0, size_t y1) {
      uint32_t count = 0;
      for (size_t y = y0; y < y1; ++y) {
        for (int x = 0; x < k.width; ++x) {
          const size_t i = y * k.width + x;
          Vec3f normal;
          if (point_map_normal(ref_points_.data(), hit_depth.data(), k.width, k.height, x, static_cast<int>(y), eye,
                               max_gap, &normal)) {
            ref_normals_[i] = normal;
            ref_depth_[i] = hit_depth[i];
            ++count;
          }
        }
      }
      valid.fetch_add(count, std::memory_order_relaxed);
    });
    reference_ = IcpReference{ref_points_.data(), ref_normals_.data(), ref_depth_.data(), k.width, k.height, k,
                              pose.inverse()};
    return valid.load();
  }

  // Gauss-Newton sums of pyramid level `level` at `estimate`.
  void icp_sums(const IcpLoopOptions& loop, int level, const Pose& estimate, double sums[kIcpSums]) {
    const IcpLevel in = icp_level_inputs(loop, level, estimate, tracking_depth(level), normals_[level].data(),
                                         intrinsics_.downsampled(level));
    // Sums per image row, added in row order: the result does not depend on
    // how the rows were spread over the threads (tracking is reproducible).
    const size_t rows = static_cast<size_t>(in.depth.height);
    row_sums_.assign(rows * kIcpSums, 0.0);
    pool_.parallel_for(0, rows, 8, [&](size_t y0, size_t y1) {
      for (size_t y = y0; y < y1; ++y) {
        double* local = &row_sums_[y * kIcpSums];
        for (int x = 0; x < in.depth.width; ++x) {
          IcpRow row;
          if (icp_row(reference_, in, x, static_cast<int>(y), &row)) add_icp_row(local, row);
        }
      }
    });
    std::fill(sums, sums + kIcpSums, 0.0);
    for (size_t y = 0; y < rows; ++y) {
      for (int i = 0; i < kIcpSums; ++i) sums[i] += row_sums_[y * kIcpSums + i];
    }
  }

  DepthView depth_view() const { return DepthView{depth0_.data(), intrinsics_.width, intrinsics_.height}; }

  // Tracking depth (smoothed) pyramid and per-level normals, once per frame.
  void build_pyramid() {
    if (pyramid_ready_) return;
    for (int l = 0; l < kPyramidLevels; ++l) {
      const Intrinsics kl = intrinsics_.downsampled(l);
      const size_t n = static_cast<size_t>(kl.width) * static_cast<size_t>(kl.height);
      pyramid_[l].resize(n);
      normals_[l].resize(n);
      const DepthView source = l == 0 ? DepthView{depth0_.data(), kl.width, kl.height} : tracking_depth(l - 1);
      float* out = pyramid_[l].data();
      pool_.parallel_for(0, static_cast<size_t>(kl.height), 8, [&](size_t y0, size_t y1) {
        for (size_t y = y0; y < y1; ++y) {
          for (int x = 0; x < kl.width; ++x) {
            out[y * kl.width + x] =
                l == 0 ? bilateral_depth(source, x, static_cast<int>(y)) : downsample_depth(source, x, static_cast<int>(y));
          }
        }
      });
      const DepthView level = tracking_depth(l);
      Vec3f* normals = normals_[l].data();
      pool_.parallel_for(0, static_cast<size_t>(kl.height), 8, [&](size_t y0, size_t y1) {
        for (size_t y = y0; y < y1; ++y) {
          for (int x = 0; x < kl.width; ++x) {
            Vec3f normal{};
            depth_normal(level, kl, x, static_cast<int>(y), &normal);
            normals[y * kl.width + x] = normal;
          }
        }
      });
    }
    pyramid_ready_ = true;
  }

  DepthView tracking_depth(int level) const {
    const Intrinsics kl = intrinsics_.downsampled(level);
    return DepthView{pyramid_[level].data(), kl.width, kl.height};
  }

  ModelView model_view() {
    return ModelView{map_.view(), static_cast<const TsdfBlock*>(blocks_.get()), volume_};
  }

  void grow_metadata(uint32_t top) {
    if (top <= slot_key_.size()) return;
    slot_key_.resize(top, BlockKey::invalid().packed());
    last_seen_.resize(top, 0);
    dirty_.resize(top, 0);
  }

  // Tile depth ranges of the given resident blocks seen from pose.
  void build_ranges(const Pose& pose, const Intrinsics& k, const std::vector<uint32_t>& slots) {
    tiles_x_ = (k.width + kRangeTile - 1) / kRangeTile;
    tiles_y_ = (k.height + kRangeTile - 1) / kRangeTile;
    const size_t tiles = static_cast<size_t>(tiles_x_) * static_cast<size_t>(tiles_y_);
    range_near_.assign(tiles, INFINITY);
    range_far_.assign(tiles, 0.0f);
    const Pose world_to_camera = pose.inverse();
    const size_t parts = part_count(pool_, slots.size(), 256);
    std::mutex merge;
    pool_.parallel_for(0, parts, 1, [&](size_t p0, size_t p1) {
      std::vector<float> near_z(tiles, INFINITY), far_z(tiles, 0.0f);
      for (size_t part = p0; part < p1; ++part) {
        for (size_t i = slots.size() * part / parts; i < slots.size() * (part + 1) / parts; ++i) {
          TileFootprint f;
          if (!block_footprint(BlockKey(slot_key_[slots[i]]), world_to_camera, k, volume_, tiles_x_, tiles_y_, &f)) {
            continue;
          }
          for (int ty = f.y0; ty <= f.y1; ++ty) {
            for (int tx = f.x0; tx <= f.x1; ++tx) {
              const size_t t = static_cast<size_t>(ty) * tiles_x_ + tx;
              near_z[t] = std::min(near_z[t], f.near_z);
              far_z[t] = std::max(far_z[t], f.far_z);
            }
          }
        }
      }
      std::lock_guard lock(merge);
      for (size_t t = 0; t < tiles; ++t) {
        range_near_[t] = std::min(range_near_[t], near_z[t]);
        range_far_[t] = std::max(range_far_[t], far_z[t]);
      }
    });
  }

  // Casts every pixel ray within its tile's range: depth (0 = miss), world
  // point, optionally colour.
  void cast_rays(const Pose& pose, const Intrinsics& k, float* depth, Vec3f* points, Rgb8* color) {
    const ModelView model = model_view();
    pool_.parallel_for(0, static_cast<size_t>(k.height), 4, [&](size_t y0, size_t y1) {
      for (size_t y = y0; y < y1; ++y) {
        for (int x = 0; x < k.width; ++x) {
          const size_t i = y * k.width + x;
          const size_t t = (y / kRangeTile) * tiles_x_ + x / kRangeTile;
          depth[i] = 0.0f;
          if (!(range_far_[t] >= range_near_[t])) continue;
          const Vec3f dir = pose.rotation * Vec3f{(static_cast<float>(x) - k.cx) / k.fx,
                                                  (static_cast<float>(y) - k.cy) / k.fy, 1.0f};
          const RayHit hit = cast_ray(model, pose.translation, dir, norm(dir), range_near_[t], range_far_[t]);
          if (!hit.hit) continue;
          depth[i] = hit.z;
          points[i] = hit.point;
          if (color) color[i] = hit.color;
        }
      }
    });
  }

  FusionOptions options_;
  VolumeParams volume_;
  BlockMap& map_;
  ThreadPool& pool_;
  uint32_t capacity_;
  std::unique_ptr<void, FreeDeleter> blocks_;
  // Per slot below the high-water mark.
  std::vector<uint64_t> slot_key_;
  std::vector<uint32_t> last_seen_;
  std::vector<uint8_t> dirty_;

  Intrinsics intrinsics_;
  std::vector<float> depth0_;  // range-filtered
  uint32_t valid_pixels_ = 0;
  const Rgb8* color_ = nullptr;
  uint32_t reference_pixels_ = 0;  // of the last raycast_reference()
  double reference_raycast_ms_ = 0;
  std::vector<float> pyramid_[kPyramidLevels];  // smoothed tracking depth per level
  std::vector<Vec3f> normals_[kPyramidLevels];
  bool pyramid_ready_ = false;

  std::vector<VisibleEntry> visible_;
  std::vector<HostBlockRef> swap_in_;

  std::vector<Vec3f> ref_points_, ref_normals_;
  std::vector<float> ref_depth_;
  IcpReference reference_;
  std::vector<double> row_sums_;  // ICP sums per image row
  double integration_ms_ = 0;

  int tiles_x_ = 0, tiles_y_ = 0;
  std::vector<float> range_near_, range_far_;
};

}  // namespace

std::unique_ptr<Backend> make_cpu_backend(const FusionOptions& options, BlockMap& map) {
  return std::make_unique<CpuBackend>(options, map);
}

}  // namespace slamcast::fusion::detail
