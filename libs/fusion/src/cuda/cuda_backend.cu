// The CUDA backend: the per-element functions of src/common as kernels over a
// pool in device memory (allocated at construction, FusionOptions::pool_blocks
// blocks) and per-frame images on the device. One stream per backend, so that
// several pipelines share a GPU; every method that returns data or changes the
// block map synchronises it before returning, so the pipeline's host calls on
// the map (another stream) always see a finished state.
//
// Allocation: each pixel walks the blocks of its truncation band (the same walk
// as the CPU) and offers every block once to a per-frame candidate map through
// its device view (find_or_insert: the first thread to offer a key gives it its
// index in the candidate list; the others find it); threads of a warp that
// offer the same key at once elect one of them first. A second kernel sorts
// the candidates by where the block map has them (pool slot, host storage, not
// present) and empties the candidate map again.

#include <cuda_runtime.h>

#include <algorithm>
#include <cstring>
#include <vector>

#include "backend.h"
#include "common/allocation.h"
#include "common/integration.h"
#include "common/raycast.h"
#include "slamcast/core/cuda/buffer.cuh"
#include "slamcast/core/cuda/check.cuh"
#include "slamcast/core/error.h"

namespace slamcast::fusion::detail {
namespace {

using cuda::DeviceBuffer;
using cuda::grid_for;
using CandidateMap = hashing::HashMap<BlockKey, uint32_t>;
using CandidateView = hashing::MapView<BlockKey, uint32_t>;

constexpr unsigned kThreads = 256;
constexpr int kImageBlockX = 32, kImageBlockY = 8;
constexpr uint32_t kInitialCandidates = 1u << 16;
// Blocks copied per transfer when reading voxels back (bounded staging memory).
constexpr size_t kStagingBlocks = 2048;

struct VisibleEntry {
  BlockKey key;
  uint32_t slot = kNoSlot;
};

struct HostEntry {
  BlockKey key;
  uint32_t value = 0;  // the block map's value (host bit set)
};

// Counters of one allocation pass, on the device.
struct CollectCounters {
  uint32_t candidates;
  uint32_t overflow;  // the candidate map or list had no room
  uint32_t resident;
  uint32_t fresh;
  uint32_t on_host;
  uint32_t failed;  // place_blocks: a map update did not do what was asked
};

// Positive floats order like their bit patterns: depth ranges merge with
// integer atomics.
__device__ __forceinline__ void atomic_min_positive(float* address, float v) {
  atomicMin(reinterpret_cast<unsigned*>(address), __float_as_uint(v));
}
__device__ __forceinline__ void atomic_max_positive(float* address, float v) {
  atomicMax(reinterpret_cast<unsigned*>(address), __float_as_uint(v));
}

__device__ __forceinline__ unsigned lane_id() { return threadIdx.x & 31u; }

dim3 image_grid(int width, int height) {
  return dim3(static_cast<unsigned>((width + kImageBlockX - 1) / kImageBlockX),
              static_cast<unsigned>((height + kImageBlockY - 1) / kImageBlockY));
}

// --- depth pyramid ----------------------------------------------------------

__global__ void bilateral_kernel(DepthView in, float* out) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= in.width || y >= in.height) return;
  out[y * in.width + x] = bilateral_depth(in, x, y);
}

__global__ void downsample_kernel(DepthView fine, int width, int height, float* out) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= width || y >= height) return;
  out[y * width + x] = downsample_depth(fine, x, y);
}

__global__ void depth_normal_kernel(DepthView depth, Intrinsics k, Vec3f* normals) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= depth.width || y >= depth.height) return;
  Vec3f n{};
  depth_normal(depth, k, x, y, &n);
  normals[y * depth.width + x] = n;
}

// --- raycasting -------------------------------------------------------------

// Tile depth ranges of blocks: the listed visible entries, or (entries ==
// nullptr) every slot below `count` that holds a block.
__global__ void footprint_kernel(const VisibleEntry* entries, uint32_t count, const uint64_t* slot_key,
                                 Pose world_to_camera, Intrinsics k, VolumeParams vp, int tiles_x, int tiles_y,
                                 float* near_z, float* far_z) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= count) return;
  const BlockKey key = entries ? entries[i].key : BlockKey(slot_key[i]);
  if (!key.valid()) return;
  TileFootprint f;
  if (!block_footprint(key, world_to_camera, k, vp, tiles_x, tiles_y, &f)) return;
  for (int ty = f.y0; ty <= f.y1; ++ty) {
    for (int tx = f.x0; tx <= f.x1; ++tx) {
      const int t = ty * tiles_x + tx;
      atomic_min_positive(&near_z[t], f.near_z);
      atomic_max_positive(&far_z[t], f.far_z);
    }
  }
}

__global__ void cast_rays_kernel(ModelView model, Pose pose, Intrinsics k, const float* near_z, const float* far_z,
                                 int tiles_x, float* depth, Vec3f* points, Rgb8* color) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= k.width || y >= k.height) return;
  const int i = y * k.width + x;
  const int t = (y / kRangeTile) * tiles_x + x / kRangeTile;
  depth[i] = 0.0f;
  const float z0 = near_z[t], z1 = far_z[t];
  if (!(z1 >= z0)) return;
  const Vec3f dir =
      pose.rotation * Vec3f{(static_cast<float>(x) - k.cx) / k.fx, (static_cast<float>(y) - k.cy) / k.fy, 1.0f};
  const RayHit hit = cast_ray(model, pose.translation, dir, norm(dir), z0, z1);
  if (!hit.hit) return;
  depth[i] = hit.z;
  points[i] = hit.point;
  if (color) color[i] = hit.color;
}

// Normals of a raycast point map; the reference keeps only points with one.
__global__ void reference_normals_kernel(const Vec3f* points, const float* hit_depth, int width, int height, Vec3f eye,
                                         float max_gap, Vec3f* normals, float* ref_depth, uint32_t* valid) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  bool ok = false;
  if (x < width && y < height) {
    const int i = y * width + x;
    Vec3f n;
    ok = point_map_normal(points, hit_depth, width, height, x, y, eye, max_gap, &n);
    normals[i] = ok ? n : Vec3f{};
    ref_depth[i] = ok ? hit_depth[i] : 0.0f;
  }
  const unsigned ballot = __ballot_sync(0xffffffffu, ok);
  if (lane_id() == 0 && ballot) atomicAdd(valid, static_cast<uint32_t>(__popc(ballot)));
}

// Preview normals: world to camera, zero where there is none.
__global__ void preview_normals_kernel(const Vec3f* points, const float* depth, int width, int height, Pose pose,
                                       float max_gap, Vec3f* normals) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= width || y >= height) return;
  Vec3f n;
  const bool ok = point_map_normal(points, depth, width, height, x, y, pose.translation, max_gap, &n);
  normals[y * width + x] = ok ? pose.rotation.transposed() * n : Vec3f{};
}

// --- ICP --------------------------------------------------------------------

// One Gauss-Newton system: rows per pixel, summed per warp (shuffles), per
// block (shared memory, double) and into the global sums (double atomics).
__global__ void __launch_bounds__(kThreads) icp_kernel(IcpReference ref, IcpLevel in, double* sums) {
  __shared__ double block_sums[kIcpSums];
  for (int i = threadIdx.x; i < kIcpSums; i += blockDim.x) block_sums[i] = 0.0;
  __syncthreads();
  const int n = in.depth.width * in.depth.height;
  const int pixel = blockIdx.x * blockDim.x + threadIdx.x;
  float row_sums[kIcpSums];
  for (int i = 0; i < kIcpSums; ++i) row_sums[i] = 0.0f;
  if (pixel < n) {
    IcpRow row;
    if (icp_row(ref, in, pixel % in.depth.width, pixel / in.depth.width, &row)) add_icp_row(row_sums, row);
  }
  for (int i = 0; i < kIcpSums; ++i) {
    float v = row_sums[i];
    for (int offset = 16; offset > 0; offset >>= 1) v += __shfl_down_sync(0xffffffffu, v, offset);
    if (lane_id() == 0 && v != 0.0f) atomicAdd(&block_sums[i], static_cast<double>(v));
  }
  __syncthreads();
  for (int i = threadIdx.x; i < kIcpSums; i += blockDim.x) {
    if (block_sums[i] != 0.0) atomicAdd(&sums[i], block_sums[i]);
  }
}

// --- allocation -------------------------------------------------------------

__global__ void collect_kernel(DepthView depth, BandFrame band, CandidateView candidates, BlockKey* list,
                               uint32_t list_capacity, CollectCounters* counters) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= depth.width || y >= depth.height) return;
  visit_pixel_blocks(depth, band, x, y, [&](BlockKey key) {
    // Threads of the warp offering the same key now: the lowest one offers it.
    const unsigned peers = __match_any_sync(__activemask(), key.packed());
    if (static_cast<unsigned>(__ffs(peers) - 1) != lane_id()) return;
    uint32_t index;
    const hashing::Status s = candidates.find_or_insert(
        key, [&] { return atomicAdd(&counters->candidates, 1u); }, &index);
    if (s == hashing::Status::kInserted) {
      if (index < list_capacity) {
        list[index] = key;
      } else {
        atomicExch(&counters->overflow, 1u);
      }
    } else if (s != hashing::Status::kPresent) {
      atomicExch(&counters->overflow, 1u);
    }
  });
}

// Removes the listed keys from the candidate map (the map is empty afterwards).
__global__ void forget_candidates_kernel(const BlockKey* list, uint32_t count, CandidateView candidates) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i < count) candidates.erase(list[i]);
}

// Sorts the candidates by where the block map has them; marks resident slots
// seen in `frame`.
__global__ void classify_kernel(const BlockKey* list, uint32_t count, BlockMapView map, CandidateView candidates,
                                uint32_t* last_seen, uint32_t frame, VisibleEntry* resident, BlockKey* fresh,
                                HostEntry* host, CollectCounters* counters) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= count) return;
  const BlockKey key = list[i];
  candidates.erase(key);
  uint32_t value;
  if (!map.find(key, &value)) {
    fresh[atomicAdd(&counters->fresh, 1u)] = key;
  } else if (on_host(value)) {
    host[atomicAdd(&counters->on_host, 1u)] = HostEntry{key, value};
  } else {
    last_seen[value] = frame;
    resident[atomicAdd(&counters->resident, 1u)] = VisibleEntry{key, value};
  }
}

// Gives the fresh and swapped-in entries (visible[first ..]) their slots.
__global__ void place_kernel(VisibleEntry* visible, uint32_t first, const uint32_t* slots, uint32_t fresh_count,
                             uint32_t count, BlockMapView map, uint64_t* slot_key, uint32_t* last_seen, uint8_t* dirty,
                             const uint8_t* swap_dirty, uint32_t frame, CollectCounters* counters) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= count) return;
  VisibleEntry& e = visible[first + i];
  const uint32_t slot = slots[i];
  const bool fresh = i < fresh_count;
  const hashing::Status s = fresh ? map.insert(e.key, slot) : map.assign(e.key, slot);
  if (s != (fresh ? hashing::Status::kInserted : hashing::Status::kAssigned)) atomicExch(&counters->failed, 1u);
  slot_key[slot] = e.key.packed();
  last_seen[slot] = frame;
  dirty[slot] = fresh ? 1 : swap_dirty[i - fresh_count];
  e.slot = slot;
}

// Fresh blocks start as TsdfBlock{}; swapped-in blocks get their voxels.
__global__ void fill_blocks_kernel(const uint32_t* slots, uint32_t fresh_count, uint32_t count,
                                   const TsdfBlock* swap_data, TsdfBlock* pool) {
  const uint32_t b = blockIdx.x;
  if (b >= count) return;
  TsdfVoxel* out = pool[slots[b]].voxels.data();
  const TsdfVoxel* in = b < fresh_count ? nullptr : swap_data[b - fresh_count].voxels.data();
  for (int v = threadIdx.x; v < kBlockVoxels; v += blockDim.x) out[v] = in ? in[v] : TsdfVoxel{};
}

// --- integration ------------------------------------------------------------

// One CUDA block per voxel block, one thread per voxel, in the order and
// arithmetic of the CPU's row loops (row_point, then voxel_point).
__global__ void __launch_bounds__(kBlockVoxels) integrate_kernel(const VisibleEntry* visible, IntegrationInputs in,
                                                                 TsdfBlock* pool, uint8_t* dirty) {
  const VisibleEntry e = visible[blockIdx.x];
  const int x = threadIdx.x & 7, y = (threadIdx.x >> 3) & 7, z = threadIdx.x >> 6;
  const BlockFrame f = block_frame(e.key.coord(), in.world_to_camera, in.volume.voxel_size);
  const Vec3f pc = voxel_point(f, row_point(f, y, z), x);
  TsdfVoxel& v = pool[e.slot].voxels[voxel_index(x, y, z)];
  const bool changed = integrate_voxel(v, pc, in);
  if (__syncthreads_or(changed) && threadIdx.x == 0) dirty[e.slot] = 1;
}

// --- swapping and reading ---------------------------------------------------

__global__ void swap_out_kernel(uint32_t count, const uint64_t* slot_key, uint32_t* last_seen, const uint8_t* dirty,
                                ViewFrustum frustum, float voxel_size, uint32_t frame, uint32_t frames,
                                SlotBlock* out, uint32_t* out_count) {
  const uint32_t s = blockIdx.x * blockDim.x + threadIdx.x;
  if (s >= count) return;
  const BlockKey key(slot_key[s]);
  if (!key.valid()) return;
  if (block_in_frustum(key, frustum, voxel_size)) {
    last_seen[s] = frame;
  } else if (frame - last_seen[s] >= frames) {
    out[atomicAdd(out_count, 1u)] = SlotBlock{key, s, dirty[s] != 0};
  }
}

__global__ void gather_blocks_kernel(const uint32_t* slots, uint32_t count, const TsdfBlock* pool, TsdfBlock* out) {
  const uint32_t b = blockIdx.x;
  if (b >= count) return;
  const TsdfVoxel* in = pool[slots[b]].voxels.data();
  TsdfVoxel* o = out[b].voxels.data();
  for (int v = threadIdx.x; v < kBlockVoxels; v += blockDim.x) o[v] = in[v];
}

__global__ void release_kernel(const uint32_t* slots, uint32_t count, uint64_t* slot_key, uint8_t* dirty,
                               bool release) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= count) return;
  dirty[slots[i]] = 0;
  if (release) slot_key[slots[i]] = BlockKey::invalid().packed();
}

// Page-locked host memory that grows to the largest size asked for.
template <class T>
class PinnedBuffer {
 public:
  PinnedBuffer() = default;
  ~PinnedBuffer() {
    if (data_) cudaFreeHost(data_);
  }
  PinnedBuffer(const PinnedBuffer&) = delete;
  PinnedBuffer& operator=(const PinnedBuffer&) = delete;
  void reserve(size_t count) {
    if (count <= capacity_) return;
    if (data_) cudaFreeHost(data_);
    data_ = nullptr;
    capacity_ = 0;
    SLAMCAST_CUDA_CHECK(cudaMallocHost(&data_, count * sizeof(T)));
    capacity_ = count;
  }
  T* data() { return data_; }

 private:
  T* data_ = nullptr;
  size_t capacity_ = 0;
};

class DeviceScope {
 public:
  explicit DeviceScope(int device) { SLAMCAST_CUDA_CHECK(cudaSetDevice(device)); }
};

class CudaBackend final : public Backend {
 public:
  CudaBackend(const FusionOptions& options, BlockMap& map)
      : device_(options.cuda_device),
        scope_(device_),
        volume_(VolumeParams::make(options.voxel_size, options.truncation, options.max_weight, options.min_depth,
                                   options.max_depth)),
        map_(map),
        capacity_(options.pool_blocks),
        candidates_(candidate_options(std::min(options.pool_blocks, kInitialCandidates))) {
    pool_.resize(capacity_);
    slot_key_.resize(capacity_);
    last_seen_.resize(capacity_);
    dirty_.resize(capacity_);
    // Every slot starts free (invalid key), unseen and clean.
    SLAMCAST_CUDA_CHECK(cudaMemsetAsync(slot_key_.data(), 0xff, slot_key_.bytes(), stream_));
    last_seen_.fill_zero(stream_);
    dirty_.fill_zero(stream_);
    counters_.resize(1);
    sums_.resize(kIcpSums);
    count_.resize(1);
    resize_candidate_lists(std::min(options.pool_blocks, kInitialCandidates));
    SLAMCAST_CUDA_CHECK(cudaMallocHost(&host_counters_, sizeof(CollectCounters)));
    stream_.synchronize();
  }
  ~CudaBackend() override {
    if (host_counters_) cudaFreeHost(host_counters_);
  }

  size_t pool_bytes() const override { return pool_.bytes(); }
  uint32_t slot_high_water() const override { return high_water_; }

  void upload_frame(const float* depth, const Rgb8* color, const Intrinsics& k) override {
    const DeviceScope scope(device_);
    intrinsics_ = k;
    const size_t n = static_cast<size_t>(k.width) * static_cast<size_t>(k.height);
    // Through pinned staging memory: DMA at full speed, and the caller's
    // buffers are free again when this returns.
    staging_depth_.reserve(n);
    std::memcpy(staging_depth_.data(), depth, n * sizeof(float));
    depth0_.resize(n);
    SLAMCAST_CUDA_CHECK(
        cudaMemcpyAsync(depth0_.data(), staging_depth_.data(), n * sizeof(float), cudaMemcpyHostToDevice, stream_));
    has_color_ = color != nullptr;
    if (color) {
      staging_color_.reserve(n);
      std::memcpy(staging_color_.data(), color, n * sizeof(Rgb8));
      color_.resize(n);
      SLAMCAST_CUDA_CHECK(
          cudaMemcpyAsync(color_.data(), staging_color_.data(), n * sizeof(Rgb8), cudaMemcpyHostToDevice, stream_));
    }
    stream_.synchronize();  // the copies belong to the upload stage's time
    pyramid_ready_ = false;
  }

  // --- tracking -------------------------------------------------------------

  uint32_t raycast_reference(const Pose& pose, const Intrinsics& k) override {
    const DeviceScope scope(device_);
    // The visible entries of the last integrated frame (all placed).
    build_ranges(pose, k, visible_.data(), visible_count_);
    const size_t n = static_cast<size_t>(k.width) * static_cast<size_t>(k.height);
    ref_points_.resize(n);
    ref_normals_.resize(n);
    ref_depth_.resize(n);
    hit_depth_.resize(n);
    cast_rays_kernel<<<image_grid(k.width, k.height), dim3(kImageBlockX, kImageBlockY), 0, stream_>>>(
        model_view(), pose, k, range_near_.data(), range_far_.data(), tiles_x_, hit_depth_.data(), ref_points_.data(),
        nullptr);
    SLAMCAST_CUDA_CHECK_LAUNCH();
    count_.fill_zero(stream_);
    reference_normals_kernel<<<image_grid(k.width, k.height), dim3(kImageBlockX, kImageBlockY), 0, stream_>>>(
        ref_points_.data(), hit_depth_.data(), k.width, k.height, pose.translation, 8.0f * volume_.voxel_size,
        ref_normals_.data(), ref_depth_.data(), count_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    uint32_t valid = 0;
    count_.download(&valid, 1, stream_);
    stream_.synchronize();
    reference_ = IcpReference{ref_points_.data(), ref_normals_.data(), ref_depth_.data(), k.width, k.height, k,
                              pose.inverse()};
    return valid;
  }

  void icp_sums(int level, const IcpStep& step, double sums[kIcpSums]) override {
    const DeviceScope scope(device_);
    build_pyramid();
    IcpLevel in;
    in.depth = tracking_depth(level);
    in.normals = normals_[level].data();
    in.intrinsics = intrinsics_.downsampled(level);
    in.estimate = step.estimate;
    in.max_distance = step.max_distance;
    in.min_normal_dot = step.min_normal_dot;
    sums_.fill_zero(stream_);
    const size_t n = static_cast<size_t>(in.depth.width) * static_cast<size_t>(in.depth.height);
    icp_kernel<<<grid_for(n, kThreads), kThreads, 0, stream_>>>(reference_, in, sums_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    sums_.download(sums, kIcpSums, stream_);
    stream_.synchronize();
  }

  // --- allocation -----------------------------------------------------------

  VisibleSummary collect_visible(const Pose& pose, uint32_t frame) override {
    const DeviceScope scope(device_);
    const BandFrame band = BandFrame::make(pose, intrinsics_, volume_);
    const DepthView depth = depth_view();
    CollectCounters c{};
    for (;;) {
      counters_.fill_zero(stream_);
      collect_kernel<<<image_grid(depth.width, depth.height), dim3(kImageBlockX, kImageBlockY), 0, stream_>>>(
          depth, band, candidates_.view(), candidate_list_.data(), candidate_capacity_, counters_.data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
      c = read_counters();
      if (!c.overflow) break;
      // Empty the candidate map again, then retry with twice the room, up to a
      // frame's worth of pool: more blocks than the pool holds cannot be placed.
      const uint32_t listed = std::min(c.candidates, candidate_capacity_);
      if (listed > 0) {
        forget_candidates_kernel<<<grid_for(listed, kThreads), kThreads, 0, stream_>>>(candidate_list_.data(), listed,
                                                                                     candidates_.view());
        SLAMCAST_CUDA_CHECK_LAUNCH();
      }
      stream_.synchronize();
      // The map (not the list) ran out of room: erased slots may be what fills it.
      if (c.candidates <= candidate_capacity_ && candidates_.reclaim_erased()) continue;
      if (candidate_capacity_ >= capacity_) {
        swap_in_.clear();
        resident_count_ = 0;
        visible_count_ = 0;
        VisibleSummary too_many;
        too_many.visible = too_many.fresh = capacity_ + 1;
        return too_many;
      }
      const uint32_t grown = candidate_capacity_ > capacity_ / 2 ? capacity_ : candidate_capacity_ * 2;
      candidates_.rehash(static_cast<size_t>(grown) * 2);
      resize_candidate_lists(grown);
    }
    if (c.candidates > 0) {
      classify_kernel<<<grid_for(c.candidates, kThreads), kThreads, 0, stream_>>>(
          candidate_list_.data(), c.candidates, map_.view(), candidates_.view(), last_seen_.data(), frame,
          visible_.data(), fresh_list_.data(), host_list_.data(), counters_.data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
      c = read_counters();
    }
    // visible_: resident, then fresh (in the order of place_blocks' fresh slots),
    // then the blocks to swap in.
    std::vector<BlockKey> fresh(c.fresh);
    std::vector<HostEntry> host(c.on_host);
    fresh_list_.download(fresh.data(), fresh.size(), stream_);
    host_list_.download(host.data(), host.size(), stream_);
    stream_.synchronize();
    // In key order, as the CPU lists them: the same blocks get the same slots
    // and host indices on both backends.
    std::sort(fresh.begin(), fresh.end());
    std::sort(host.begin(), host.end(), [](const HostEntry& a, const HostEntry& b) { return a.key < b.key; });
    std::vector<VisibleEntry> tail;
    tail.reserve(fresh.size() + host.size());
    for (const BlockKey& k : fresh) tail.push_back({k, kNoSlot});
    swap_in_.clear();
    for (const HostEntry& h : host) {
      tail.push_back({h.key, kNoSlot});
      swap_in_.push_back({h.key, host_index(h.value)});
    }
    if (!tail.empty()) {
      SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(visible_.data() + c.resident, tail.data(), tail.size() * sizeof(VisibleEntry),
                                          cudaMemcpyHostToDevice, stream_));
    }
    resident_count_ = c.resident;
    visible_count_ = c.resident + c.fresh + c.on_host;

    VisibleSummary summary;
    summary.resident = c.resident;
    summary.fresh = c.fresh;
    summary.on_host = c.on_host;
    summary.visible = visible_count_;
    return summary;
  }

  std::vector<HostBlockRef> swap_in_list() override { return swap_in_; }

  void place_blocks(std::span<const uint32_t> fresh_slots, std::span<const uint32_t> swap_slots,
                    std::span<const TsdfBlock> swap_data, std::span<const uint8_t> swap_dirty,
                    uint32_t frame) override {
    const DeviceScope scope(device_);
    const uint32_t n = static_cast<uint32_t>(fresh_slots.size() + swap_slots.size());
    if (n == 0) return;
    std::vector<uint32_t> slots(fresh_slots.begin(), fresh_slots.end());
    slots.insert(slots.end(), swap_slots.begin(), swap_slots.end());
    for (uint32_t s : slots) high_water_ = std::max(high_water_, s + 1);
    place_slots_.upload(slots, stream_);
    swap_dirty_.upload(swap_dirty.data(), swap_dirty.size(), stream_);
    swap_data_.upload(swap_data.data(), swap_data.size(), stream_);
    counters_.fill_zero(stream_);
    const uint32_t first = visible_count_ - n;
    place_kernel<<<grid_for(n, kThreads), kThreads, 0, stream_>>>(
        visible_.data(), first, place_slots_.data(), static_cast<uint32_t>(fresh_slots.size()), n, map_.view(),
        slot_key_.data(), last_seen_.data(), dirty_.data(), swap_dirty_.data(), frame, counters_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    fill_blocks_kernel<<<n, kThreads, 0, stream_>>>(place_slots_.data(), static_cast<uint32_t>(fresh_slots.size()), n,
                                                    swap_data_.data(), pool_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    const CollectCounters c = read_counters();
    if (c.failed) throw_error(ErrorCode::kInternal, "fusion: a block map update failed although room was reserved");
  }

  void discard_visible() override {
    visible_count_ = resident_count_;
    swap_in_.clear();
  }

  void integrate(const Pose& pose) override {
    const DeviceScope scope(device_);
    if (visible_count_ == 0) return;
    IntegrationInputs in;
    in.depth = depth_view();
    in.color = has_color_ ? color_.data() : nullptr;
    in.intrinsics = intrinsics_;
    in.world_to_camera = pose.inverse();
    in.volume = volume_;
    integrate_kernel<<<visible_count_, kBlockVoxels, 0, stream_>>>(visible_.data(), in, pool_.data(), dirty_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    // Finished here, so that the stage timings of process() measure it.
    stream_.synchronize();
  }

  // --- swapping -------------------------------------------------------------

  std::vector<SlotBlock> swap_out_candidates(const ViewFrustum& frustum, uint32_t frame, uint32_t frames) override {
    const DeviceScope scope(device_);
    if (high_water_ == 0) return {};
    slot_blocks_.resize(std::max<size_t>(slot_blocks_.size(), high_water_));
    count_.fill_zero(stream_);
    swap_out_kernel<<<grid_for(high_water_, kThreads), kThreads, 0, stream_>>>(
        high_water_, slot_key_.data(), last_seen_.data(), dirty_.data(), frustum, volume_.voxel_size, frame, frames,
        slot_blocks_.data(), count_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    uint32_t count = 0;
    count_.download(&count, 1, stream_);
    stream_.synchronize();
    std::vector<SlotBlock> out(count);
    if (count == 0) return out;
    slot_blocks_.download(out.data(), count, stream_);
    stream_.synchronize();
    // Slot order, as the CPU lists them.
    std::sort(out.begin(), out.end(), [](const SlotBlock& a, const SlotBlock& b) { return a.slot < b.slot; });
    return out;
  }

  // Rare (only when the pool is full): on the host, from the metadata.
  std::vector<SlotBlock> eviction_candidates(uint32_t count, uint32_t frame) override {
    const DeviceScope scope(device_);
    const Metadata m = download_metadata();
    std::vector<std::pair<uint32_t, uint32_t>> age;  // (frames since seen, slot)
    for (uint32_t s = 0; s < high_water_; ++s) {
      if (BlockKey(m.keys[s]).valid() && m.last_seen[s] != frame) age.emplace_back(frame - m.last_seen[s], s);
    }
    count = std::min<uint32_t>(count, static_cast<uint32_t>(age.size()));
    std::partial_sort(age.begin(), age.begin() + count, age.end(), std::greater<>());
    std::vector<SlotBlock> out;
    for (uint32_t i = 0; i < count; ++i) {
      const uint32_t s = age[i].second;
      out.push_back({BlockKey(m.keys[s]), s, m.dirty[s] != 0});
    }
    return out;
  }

  std::vector<SlotBlock> visible_blocks() override {
    const DeviceScope scope(device_);
    std::vector<SlotBlock> out;
    if (visible_count_ == 0) return out;
    std::vector<VisibleEntry> visible(visible_count_);
    visible_.download(visible.data(), visible_count_, stream_);
    const Metadata m = download_metadata();  // synchronises
    out.reserve(visible.size());
    for (const VisibleEntry& e : visible) out.push_back({e.key, e.slot, m.dirty[e.slot] != 0});
    return out;
  }

  std::vector<SlotBlock> dirty_resident() override {
    const DeviceScope scope(device_);
    const Metadata m = download_metadata();
    std::vector<SlotBlock> out;
    for (uint32_t s = 0; s < high_water_; ++s) {
      if (BlockKey(m.keys[s]).valid() && m.dirty[s]) out.push_back({BlockKey(m.keys[s]), s, true});
    }
    return out;
  }

  void read_blocks(std::span<const uint32_t> slots, TsdfBlock* out) override {
    const DeviceScope scope(device_);
    for (size_t i = 0; i < slots.size(); i += kStagingBlocks) {
      const uint32_t n = static_cast<uint32_t>(std::min(kStagingBlocks, slots.size() - i));
      read_slots_.upload(slots.data() + i, n, stream_);
      staging_.resize(kStagingBlocks);
      gather_blocks_kernel<<<n, kThreads, 0, stream_>>>(read_slots_.data(), n, pool_.data(), staging_.data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
      staging_.download(out + i, n, stream_);
      stream_.synchronize();
    }
  }

  void clear_dirty(std::span<const uint32_t> slots) override { update_slots(slots, false); }
  void release_slots(std::span<const uint32_t> slots) override { update_slots(slots, true); }

  void forget_visible() override {
    swap_in_.clear();
    visible_count_ = 0;
    resident_count_ = 0;
  }

  void keep_visible(std::span<const SlotBlock> kept) override {
    const DeviceScope scope(device_);
    std::vector<VisibleEntry> entries;
    entries.reserve(kept.size());
    for (const SlotBlock& b : kept) entries.push_back({b.key, b.slot});
    visible_.upload(entries, stream_);
    stream_.synchronize();  // `entries` is pageable host memory
    swap_in_.clear();
    visible_count_ = resident_count_ = static_cast<uint32_t>(entries.size());
  }

  // --- preview --------------------------------------------------------------

  void raycast_image(const Pose& pose, const Intrinsics& k, RaycastImage& out) override {
    const DeviceScope scope(device_);
    build_ranges(pose, k, nullptr, high_water_);
    const size_t n = static_cast<size_t>(k.width) * static_cast<size_t>(k.height);
    DeviceBuffer<float> depth(n);
    DeviceBuffer<Vec3f> points(n), normals(n);
    DeviceBuffer<Rgb8> color(n);
    color.fill_zero(stream_);
    cast_rays_kernel<<<image_grid(k.width, k.height), dim3(kImageBlockX, kImageBlockY), 0, stream_>>>(
        model_view(), pose, k, range_near_.data(), range_far_.data(), tiles_x_, depth.data(), points.data(),
        color.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    preview_normals_kernel<<<image_grid(k.width, k.height), dim3(kImageBlockX, kImageBlockY), 0, stream_>>>(
        points.data(), depth.data(), k.width, k.height, pose, 8.0f * volume_.voxel_size, normals.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    out.intrinsics = k;
    out.depth.resize(k.width, k.height, 0.0f);
    out.normal.resize(k.width, k.height, Vec3f{});
    out.color.resize(k.width, k.height, Rgb8{});
    depth.download(out.depth.data(), n, stream_);
    normals.download(out.normal.data(), n, stream_);
    color.download(out.color.data(), n, stream_);
    stream_.synchronize();
  }

 private:
  struct Metadata {
    std::vector<uint64_t> keys;
    std::vector<uint32_t> last_seen;
    std::vector<uint8_t> dirty;
  };

  static hashing::TableOptions candidate_options(uint32_t list_capacity) {
    hashing::TableOptions t;
    t.capacity = static_cast<size_t>(list_capacity) * 2;
    t.backend = slamcast::Backend::kCuda;
    // Keys enter and leave through views every frame: the locked mode reuses
    // erased slots, so the map never fills up with them.
    t.insertion = hashing::Insertion::kLocked;
    return t;
  }

  void resize_candidate_lists(uint32_t capacity) {
    candidate_capacity_ = capacity;
    candidate_list_.resize(capacity);
    visible_.resize(capacity);
    fresh_list_.resize(capacity);
    host_list_.resize(capacity);
  }

  CollectCounters read_counters() {
    SLAMCAST_CUDA_CHECK(
        cudaMemcpyAsync(host_counters_, counters_.data(), sizeof(CollectCounters), cudaMemcpyDeviceToHost, stream_));
    stream_.synchronize();
    return *host_counters_;
  }

  Metadata download_metadata() {
    Metadata m;
    m.keys.resize(high_water_);
    m.last_seen.resize(high_water_);
    m.dirty.resize(high_water_);
    slot_key_.download(m.keys.data(), high_water_, stream_);
    last_seen_.download(m.last_seen.data(), high_water_, stream_);
    dirty_.download(m.dirty.data(), high_water_, stream_);
    stream_.synchronize();
    return m;
  }

  void update_slots(std::span<const uint32_t> slots, bool release) {
    const DeviceScope scope(device_);
    if (slots.empty()) return;
    update_slots_.upload(slots.data(), slots.size(), stream_);
    release_kernel<<<grid_for(slots.size(), kThreads), kThreads, 0, stream_>>>(
        update_slots_.data(), static_cast<uint32_t>(slots.size()), slot_key_.data(), dirty_.data(), release);
    SLAMCAST_CUDA_CHECK_LAUNCH();
    stream_.synchronize();
  }

  DepthView depth_view() const { return DepthView{depth0_.data(), intrinsics_.width, intrinsics_.height}; }
  DepthView tracking_depth(int level) const {
    const Intrinsics kl = intrinsics_.downsampled(level);
    return DepthView{pyramid_[level].data(), kl.width, kl.height};
  }

  void build_pyramid() {
    if (pyramid_ready_) return;
    for (int l = 0; l < kPyramidLevels; ++l) {
      const Intrinsics kl = intrinsics_.downsampled(l);
      const size_t n = static_cast<size_t>(kl.width) * static_cast<size_t>(kl.height);
      pyramid_[l].resize(n);
      normals_[l].resize(n);
      const dim3 grid = image_grid(kl.width, kl.height), block(kImageBlockX, kImageBlockY);
      if (l == 0) {
        bilateral_kernel<<<grid, block, 0, stream_>>>(depth_view(), pyramid_[0].data());
      } else {
        downsample_kernel<<<grid, block, 0, stream_>>>(tracking_depth(l - 1), kl.width, kl.height, pyramid_[l].data());
      }
      SLAMCAST_CUDA_CHECK_LAUNCH();
      depth_normal_kernel<<<grid, block, 0, stream_>>>(tracking_depth(l), kl, normals_[l].data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
    }
    pyramid_ready_ = true;
  }

  ModelView model_view() { return ModelView{map_.view(), pool_.data(), volume_}; }

  // Tile depth ranges of the listed entries (or every slot below `count`).
  void build_ranges(const Pose& pose, const Intrinsics& k, const VisibleEntry* entries, uint32_t count) {
    tiles_x_ = (k.width + kRangeTile - 1) / kRangeTile;
    tiles_y_ = (k.height + kRangeTile - 1) / kRangeTile;
    const size_t tiles = static_cast<size_t>(tiles_x_) * static_cast<size_t>(tiles_y_);
    range_near_.resize(tiles);
    range_far_.resize(tiles);
    // Near: bytes 0x7f, i.e. 3.4e38 (larger than any depth; memset cannot write
    // +inf); far: 0. A tile no block covers keeps near > far and casts no ray.
    SLAMCAST_CUDA_CHECK(cudaMemsetAsync(range_near_.data(), 0x7f, range_near_.bytes(), stream_));
    range_far_.fill_zero(stream_);
    if (count > 0) {
      footprint_kernel<<<grid_for(count, kThreads), kThreads, 0, stream_>>>(
          entries, count, slot_key_.data(), pose.inverse(), k, volume_, tiles_x_, tiles_y_, range_near_.data(),
          range_far_.data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
    }
  }

  int device_;
  DeviceScope scope_;
  VolumeParams volume_;
  BlockMap& map_;
  uint32_t capacity_;
  cuda::Stream stream_;
  DeviceBuffer<TsdfBlock> pool_;
  // Per slot.
  DeviceBuffer<uint64_t> slot_key_;
  DeviceBuffer<uint32_t> last_seen_;
  DeviceBuffer<uint8_t> dirty_;
  uint32_t high_water_ = 0;

  Intrinsics intrinsics_;
  DeviceBuffer<float> depth0_;
  DeviceBuffer<Rgb8> color_;
  PinnedBuffer<float> staging_depth_;
  PinnedBuffer<Rgb8> staging_color_;
  bool has_color_ = false;
  DeviceBuffer<float> pyramid_[kPyramidLevels];
  DeviceBuffer<Vec3f> normals_[kPyramidLevels];
  bool pyramid_ready_ = false;

  // Allocation.
  CandidateMap candidates_;
  uint32_t candidate_capacity_ = 0;
  DeviceBuffer<BlockKey> candidate_list_, fresh_list_;
  DeviceBuffer<HostEntry> host_list_;
  DeviceBuffer<VisibleEntry> visible_;
  uint32_t resident_count_ = 0, visible_count_ = 0;
  std::vector<HostBlockRef> swap_in_;
  DeviceBuffer<CollectCounters> counters_;
  CollectCounters* host_counters_ = nullptr;
  DeviceBuffer<uint32_t> place_slots_, read_slots_, update_slots_, count_;
  DeviceBuffer<uint8_t> swap_dirty_;
  DeviceBuffer<TsdfBlock> swap_data_, staging_;
  DeviceBuffer<SlotBlock> slot_blocks_;

  // Tracking.
  DeviceBuffer<Vec3f> ref_points_, ref_normals_;
  DeviceBuffer<float> ref_depth_, hit_depth_;
  DeviceBuffer<double> sums_;
  IcpReference reference_;

  int tiles_x_ = 0, tiles_y_ = 0;
  DeviceBuffer<float> range_near_, range_far_;
};

}  // namespace

void select_cuda_device(int device) { SLAMCAST_CUDA_CHECK(cudaSetDevice(device)); }

std::unique_ptr<Backend> make_cuda_backend(const FusionOptions& options, BlockMap& map) {
  return std::make_unique<CudaBackend>(options, map);
}

}  // namespace slamcast::fusion::detail
