// The CUDA backend: the per-element functions of src/common as kernels over a
// pool in device memory (allocated at construction, FusionOptions::pool_blocks
// blocks) and per-frame images on the device. One stream per backend, so that
// several pipelines share a GPU, and as few host waits per frame as the
// Backend interface allows: host arrays go to the device through pinned
// staging memory (no pageable copy, which would synchronise the stream),
// scratch buffers only grow (cudaFree waits for the whole device), and a
// method waits for the stream only where it returns device data (counts,
// lists, the tracking outcome, voxels). The frame upload (with its range
// filter), the slot updates and the swap-out's map updates do not wait; the
// placement of new blocks and the integration are finished by the swap-out
// selection's wait (or by any other call first). Tracking waits once: the
// whole ICP schedule is enqueued, its loop state lives on the device
// (common/icp_loop.h). A frame waits 3 times in the backend (tracking,
// allocation, swap-out list with its voxels), 2 without tracking, plus the
// first frames' long lists.
//
// Allocation: each pixel walks the blocks of its truncation band (the same walk
// as the CPU); threads of a warp that reach the same block at once elect one of
// them. A block in the pool (most of a frame's: ~97 % at 5 mm) is listed by the
// thread that first marks its slot with the pass number; the map is only read
// (find_unchanging), so these blocks take no lock and no insertion. The others
// (new, or on the host) are offered to a per-frame candidate map
// (find_or_insert: the first thread to offer a key gives it its index in the
// candidate list; the others find it). A second kernel sorts the candidates
// into new and swapped-in blocks and empties the candidate map again.

#include <cuda_runtime.h>

#include <cub/device/device_radix_sort.cuh>
#include <cub/device/device_scan.cuh>

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cstring>
#include <vector>

#include "backend.h"
#include "common/allocation.h"
#include "common/integration.h"
#include "common/icp_loop.h"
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
// Entries read back with the counts of a pass, in the same transfer; a pass
// that lists more waits for a second one.
constexpr uint32_t kListReadback = 2048;
// Swap-out / eviction blocks whose voxels the selection pass writes straight
// into pinned host memory (6 MiB), and the grid that copies them.
constexpr uint32_t kPrefetchBlocks = 1024;
constexpr uint32_t kPrefetchGrid = 256;
// Blocks per transfer of read_blocks() (bounded pinned memory: 3 MiB).
constexpr size_t kReadChunk = 512;
// Swapped-in voxels of one frame up to this (~1400 blocks) go through pinned
// memory; it bounds the staging memory per session (two buffers of it).
constexpr size_t kStageDataLimit = size_t{8} << 20;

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
  uint32_t candidates;  // blocks not in the pool
  uint32_t overflow;    // the candidate map or a list had no room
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

// Rays: each warp takes an 8x4 patch of pixels inside one range tile, not a
// 32x1 row across four: its rays share their depth range and cross the same
// blocks, so fewer lanes idle while the slowest ray of the warp marches. Thread
// blocks are kRayPatches such patches stacked: small blocks, so that an SM
// takes a new one as soon as its few warps are done rather than when the
// slowest of eight is.
constexpr int kRayPatchX = 8, kRayPatchY = 4, kRayPatches = 1;
static_assert(kRayPatchX * kRayPatchY == 32 && kRangeTile % kRayPatchX == 0 && kRangeTile % kRayPatchY == 0);

dim3 ray_grid(int width, int height) {
  return dim3(static_cast<unsigned>((width + kRayPatchX - 1) / kRayPatchX),
              static_cast<unsigned>((height + kRayPatchY * kRayPatches - 1) / (kRayPatchY * kRayPatches)));
}
const dim3 kRayBlock(32, kRayPatches);

// Latency-bound (dependent lookups per ray): at most 80 registers, so that
// 24 warps share an SM.
__global__ void __launch_bounds__(32 * kRayPatches, 24 / kRayPatches)
    cast_rays_kernel(ModelView model, Pose pose, Intrinsics k, const float* near_z, const float* far_z, int tiles_x,
                     float* depth, Vec3f* points, Rgb8* color) {
  const int x = blockIdx.x * kRayPatchX + threadIdx.x % kRayPatchX;
  const int y = (blockIdx.y * kRayPatches + threadIdx.y) * kRayPatchY + threadIdx.x / kRayPatchX;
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

// One frame's tracking on the device: the loop state (common/icp_loop.h), the
// counts it starts from, the final quality sums and the reduction's block
// counter; read back once per frame.
struct TrackingDevice {
  IcpLoopState loop;
  uint32_t reference_pixels;  // raycast pixels with a point and a normal
  uint32_t valid_pixels;      // of the uploaded depth
  uint32_t blocks_done;       // blocks of the running step kernel that wrote their sums
  double quality[kIcpSums];
};

// One pyramid level of the uploaded frame.
struct IcpImage {
  DepthView depth;
  const Vec3f* normals;
  Intrinsics intrinsics;
};

__global__ void icp_start_kernel(TrackingDevice* t, Pose initial, int width, int height) {
  t->loop = icp_loop_start(initial, t->reference_pixels, t->valid_pixels, width, height);
  t->blocks_done = 0;
  for (int i = 0; i < kIcpSums; ++i) t->quality[i] = 0.0;
}

__device__ __forceinline__ double warp_sum(double v) {
  for (int offset = 16; offset > 0; offset >>= 1) v += __shfl_down_sync(0xffffffffu, v, offset);
  return v;
}

// One Gauss-Newton step of `level` (or, `quality`, the final sums of level 0),
// reading the estimate from and writing the step to t->loop: a step of a
// level that converged, or of a loop that failed, exits at once, so the host
// enqueues every step of the schedule without waiting for any. Rows in double
// per thread (grid-stride), summed per warp and block in a fixed order into
// one partial per block; the block that finishes last adds the partials (in
// block order: the sums do not depend on the schedule), solves and updates.
__global__ void __launch_bounds__(kThreads) icp_step_kernel(IcpReference ref, IcpImage image, IcpLoopOptions o,
                                                            int level, bool quality, TrackingDevice* t,
                                                            double* partials) {
  __shared__ double warp_sums[kThreads / 32][kIcpSums];
  __shared__ double sums[kIcpSums];
  __shared__ bool last;
  const IcpLoopState s = t->loop;
  if (quality ? s.not_started != 0 : !icp_level_active(s, level)) return;
  const IcpLevel in = icp_level_inputs(o, level, s.estimate, image.depth, image.normals, image.intrinsics);
  double acc[kIcpSums];
#pragma unroll
  for (int i = 0; i < kIcpSums; ++i) acc[i] = 0.0;
  const int width = in.depth.width, n = width * in.depth.height;
  for (int p = blockIdx.x * blockDim.x + threadIdx.x; p < n; p += gridDim.x * blockDim.x) {
    IcpRow row;
    if (icp_row(ref, in, p % width, p / width, &row)) add_icp_row(acc, row);
  }
  const unsigned warp = threadIdx.x / 32;
#pragma unroll
  for (int i = 0; i < kIcpSums; ++i) {
    const double v = warp_sum(acc[i]);
    if (lane_id() == 0) warp_sums[warp][i] = v;
  }
  __syncthreads();
  if (threadIdx.x < kIcpSums) {
    double v = 0.0;
    for (unsigned w = 0; w < kThreads / 32; ++w) v += warp_sums[w][threadIdx.x];
    partials[blockIdx.x * kIcpSums + threadIdx.x] = v;
    __threadfence();
  }
  __syncthreads();
  if (threadIdx.x == 0) last = atomicAdd(&t->blocks_done, 1u) == gridDim.x - 1;
  __syncthreads();
  if (!last) return;
  for (unsigned i = warp; i < kIcpSums; i += kThreads / 32) {
    double v = 0.0;
    for (unsigned b = lane_id(); b < gridDim.x; b += 32) v += __ldcg(&partials[b * kIcpSums + i]);
    v = warp_sum(v);
    if (lane_id() == 0) sums[i] = v;
  }
  __syncthreads();
  if (threadIdx.x != 0) return;
  t->blocks_done = 0;
  if (quality) {
    for (int i = 0; i < kIcpSums; ++i) t->quality[i] = sums[i];
  } else {
    IcpLoopState next = s;
    icp_iterate(next, sums, level, o);
    t->loop = next;
  }
}

// The depth range of the upload, and the number of valid pixels.
__global__ void range_filter_kernel(const float* raw, uint32_t count, VolumeParams volume, float* depth,
                                    uint32_t* valid) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  bool ok = false;
  if (i < count) {
    const float d = depth_in_range(raw[i], volume);
    depth[i] = d;
    ok = d > 0.0f;
  }
  const unsigned ballot = __ballot_sync(0xffffffffu, ok);
  if (lane_id() == 0 && ballot) atomicAdd(valid, static_cast<uint32_t>(__popc(ballot)));
}

// --- allocation -------------------------------------------------------------

// The slots of a pass's resident blocks, their list, and the frame's marks.
struct ResidentListing {
  uint32_t* pass_mark;  // per slot: the last pass that listed the slot
  uint32_t pass;
  uint32_t* last_seen;
  uint32_t frame;
  VisibleEntry* list;
  uint32_t capacity;
};

__global__ void collect_kernel(DepthView depth, BandFrame band, BlockMapView map, ResidentListing resident,
                               CandidateView candidates, BlockKey* list, uint32_t list_capacity,
                               CollectCounters* counters) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
  if (x >= depth.width || y >= depth.height) return;
  visit_pixel_blocks(depth, band, x, y, [&](BlockKey key) {
    // Threads of the warp offering the same key now: the lowest one offers it.
    const unsigned peers = __match_any_sync(__activemask(), key.packed());
    if (static_cast<unsigned>(__ffs(peers) - 1) != lane_id()) return;
    uint32_t value;
    if (map.find_unchanging(key, &value) && !on_host(value)) {
      // A stale plain read only costs the exchange, which decides.
      uint32_t& mark = resident.pass_mark[value];
      if (mark == resident.pass || atomicExch(&mark, resident.pass) == resident.pass) return;
      resident.last_seen[value] = resident.frame;
      const uint32_t index = atomicAdd(&counters->resident, 1u);
      if (index < resident.capacity) {
        resident.list[index] = VisibleEntry{key, value};
      } else {
        atomicExch(&counters->overflow, 1u);
      }
      return;
    }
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

// Sorts the candidates into new blocks and blocks on the host, and empties the
// candidate map of them.
__global__ void classify_kernel(const BlockKey* list, uint32_t list_capacity, BlockMapView map,
                                CandidateView candidates, BlockKey* fresh, HostEntry* host,
                                CollectCounters* counters) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= min(counters->candidates, list_capacity)) return;
  const BlockKey key = list[i];
  candidates.erase(key);
  uint32_t value;
  if (map.find_unchanging(key, &value)) {
    // Only host blocks get here (collect listed the resident ones).
    host[atomicAdd(&counters->on_host, 1u)] = HostEntry{key, value};
  } else {
    fresh[atomicAdd(&counters->fresh, 1u)] = key;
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

// Swap-out selection, stable (slot order, as the CPU lists them): flags, an
// exclusive scan of the flags, then each selected slot writes its entry.
__global__ void swap_out_flags_kernel(uint32_t count, const uint64_t* slot_key, uint32_t* last_seen,
                                      ViewFrustum frustum, float voxel_size, uint32_t frame, uint32_t frames,
                                      uint32_t* flags) {
  const uint32_t s = blockIdx.x * blockDim.x + threadIdx.x;
  if (s >= count) return;
  uint32_t flag = 0;
  const BlockKey key(slot_key[s]);
  if (key.valid()) {
    if (block_in_frustum(key, frustum, voxel_size)) {
      last_seen[s] = frame;
    } else if (frame - last_seen[s] >= frames) {
      flag = 1;
    }
  }
  flags[s] = flag;
}

__global__ void scatter_selected_kernel(uint32_t count, const uint32_t* flags, const uint32_t* positions,
                                        const uint64_t* slot_key, const uint8_t* dirty, SlotBlock* out,
                                        uint32_t* out_count) {
  const uint32_t s = blockIdx.x * blockDim.x + threadIdx.x;
  if (s >= count) return;
  if (flags[s]) out[positions[s]] = SlotBlock{BlockKey(slot_key[s]), s, dirty[s] != 0};
  if (s == count - 1) *out_count = positions[s] + flags[s];
}

// Eviction order as the CPU's: (frames since seen, slot), largest first, as
// one 64-bit sort key; 0 for slots that are free or seen in `frame`.
__global__ void eviction_keys_kernel(uint32_t count, const uint64_t* slot_key, const uint32_t* last_seen,
                                     uint32_t frame, uint64_t* keys, uint32_t* eligible) {
  const uint32_t s = blockIdx.x * blockDim.x + threadIdx.x;
  bool ok = false;
  if (s < count) {
    ok = BlockKey(slot_key[s]).valid() && last_seen[s] != frame;
    keys[s] = ok ? (static_cast<uint64_t>(frame - last_seen[s]) << 32) | s : 0;
  }
  const unsigned ballot = __ballot_sync(0xffffffffu, ok);
  if (lane_id() == 0 && ballot) atomicAdd(eligible, static_cast<uint32_t>(__popc(ballot)));
}

// The first min(count, *eligible) sorted keys as blocks.
__global__ void eviction_list_kernel(const uint64_t* sorted, uint32_t count, const uint32_t* eligible,
                                     const uint64_t* slot_key, const uint8_t* dirty, SlotBlock* out) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= count || i >= *eligible) return;
  const uint32_t s = static_cast<uint32_t>(sorted[i]);
  out[i] = SlotBlock{BlockKey(slot_key[s]), s, dirty[s] != 0};
}

// Copies whole blocks as 32-bit words: a warp moves 128 contiguous bytes, which
// also suits writes into mapped host memory (over PCIe).
static_assert(sizeof(TsdfBlock) % sizeof(uint32_t) == 0);
constexpr int kBlockWords = static_cast<int>(sizeof(TsdfBlock) / sizeof(uint32_t));

__device__ __forceinline__ void copy_block(const TsdfBlock& in, TsdfBlock& out) {
  const uint32_t* from = reinterpret_cast<const uint32_t*>(&in);
  uint32_t* to = reinterpret_cast<uint32_t*>(&out);
  for (int w = threadIdx.x; w < kBlockWords; w += blockDim.x) to[w] = from[w];
}

__global__ void gather_blocks_kernel(const uint32_t* slots, uint32_t count, const TsdfBlock* pool, TsdfBlock* out) {
  const uint32_t b = blockIdx.x;
  if (b < count) copy_block(pool[slots[b]], out[b]);
}

// The voxels of the first min(*count, limit) listed blocks (count known only
// on the device), into `out` (mapped host memory).
__global__ void prefetch_blocks_kernel(const SlotBlock* list, const uint32_t* count, uint32_t limit,
                                       const TsdfBlock* pool, TsdfBlock* out) {
  const uint32_t n = min(*count, limit);
  for (uint32_t b = blockIdx.x; b < n; b += gridDim.x) copy_block(pool[list[b].slot], out[b]);
}

// Swap-out: the map entries take the host storage values, the slots are freed.
__global__ void move_to_host_kernel(const SlotBlock* blocks, const uint32_t* host_values, uint32_t count,
                                    BlockMapView map, uint64_t* slot_key, uint8_t* dirty, uint32_t* failed) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= count) return;
  const SlotBlock b = blocks[i];
  if (map.assign(b.key, host_values[i]) != hashing::Status::kAssigned) atomicExch(failed, 1u);
  slot_key[b.slot] = BlockKey::invalid().packed();
  dirty[b.slot] = 0;
}

__global__ void release_kernel(const uint32_t* slots, uint32_t count, uint64_t* slot_key, uint8_t* dirty,
                               bool release) {
  const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= count) return;
  dirty[slots[i]] = 0;
  if (release) slot_key[slots[i]] = BlockKey::invalid().packed();
}

// Page-locked host memory that grows to the largest size asked for, mapped into
// the device's address space (kernels may write it directly: zero-copy).
template <class T>
class PinnedBuffer {
 public:
  PinnedBuffer() = default;
  ~PinnedBuffer() {
    if (data_) cudaFreeHost(data_);
  }
  PinnedBuffer(const PinnedBuffer&) = delete;
  PinnedBuffer& operator=(const PinnedBuffer&) = delete;
  // Discards the contents when it grows.
  void reserve(size_t count) {
    if (count <= capacity_) return;
    if (data_) cudaFreeHost(data_);
    data_ = nullptr;
    device_ = nullptr;
    capacity_ = 0;
    SLAMCAST_CUDA_CHECK(cudaHostAlloc(reinterpret_cast<void**>(&data_), count * sizeof(T), cudaHostAllocMapped));
    SLAMCAST_CUDA_CHECK(cudaHostGetDevicePointer(reinterpret_cast<void**>(&device_), data_, 0));
    capacity_ = count;
  }
  T* data() { return data_; }
  T* device_data() { return device_; }  // the same memory, as kernels address it
  size_t capacity() const { return capacity_; }

 private:
  T* data_ = nullptr;
  T* device_ = nullptr;
  size_t capacity_ = 0;
};

class Event {
 public:
  explicit Event(bool timing = false) {
    SLAMCAST_CUDA_CHECK(cudaEventCreateWithFlags(&event_, timing ? cudaEventDefault : cudaEventDisableTiming));
  }
  ~Event() {
    if (event_) cudaEventDestroy(event_);
  }
  Event(const Event&) = delete;
  Event& operator=(const Event&) = delete;
  void record(cudaStream_t stream) { SLAMCAST_CUDA_CHECK(cudaEventRecord(event_, stream)); }
  cudaEvent_t get() const { return event_; }
  // Returns at once when nothing was recorded yet or the work before it is
  // done; says whether it had to wait.
  bool wait_if_pending() const {
    const cudaError_t done = cudaEventQuery(event_);
    if (done == cudaSuccess) return false;
    if (done != cudaErrorNotReady) SLAMCAST_CUDA_CHECK(done);
    SLAMCAST_CUDA_CHECK(cudaEventSynchronize(event_));
    return true;
  }

 private:
  cudaEvent_t event_ = nullptr;
};

// Host arrays on their way to the device go through pinned memory: from there
// cudaMemcpyAsync is a DMA in stream order, while from pageable memory it first
// synchronises the stream. Two buffers take turns, and a batch reuses one only
// after the copies of its last batch have left it: the batch before it may
// still be in flight (allocation's visible list while the placement is staged).
class UploadStage {
 public:
  explicit UploadStage(std::atomic<uint64_t>& waits) : waits_(waits) {}
  static size_t room(size_t bytes) { return (bytes + 255) & ~size_t{255}; }

  // Starts a batch of at most `bytes` (the sum of room() of its arrays).
  void begin(size_t bytes) {
    turn_ ^= 1;
    Half& h = halves_[turn_];
    if (h.done.wait_if_pending()) waits_.fetch_add(1, std::memory_order_relaxed);
    if (bytes > h.buffer.capacity()) h.buffer.reserve(std::max(bytes, 2 * h.buffer.capacity()));
    used_ = 0;
  }
  template <class T>
  void copy(T* device, const T* host, size_t count, cudaStream_t stream) {
    if (count == 0) return;
    Half& h = halves_[turn_];
    const size_t bytes = count * sizeof(T);
    if (used_ + bytes > h.buffer.capacity()) throw_error(ErrorCode::kInternal, "fusion: upload batch overflows");
    std::byte* at = h.buffer.data() + used_;
    std::memcpy(at, host, bytes);
    SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(device, at, bytes, cudaMemcpyHostToDevice, stream));
    used_ += room(bytes);
  }
  // Host pieces (one element each) to consecutive device elements, in one transfer.
  template <class T>
  void gather(T* device, std::span<const T* const> pieces, cudaStream_t stream) {
    if (pieces.empty()) return;
    Half& h = halves_[turn_];
    const size_t bytes = pieces.size() * sizeof(T);
    if (used_ + bytes > h.buffer.capacity()) throw_error(ErrorCode::kInternal, "fusion: upload batch overflows");
    std::byte* at = h.buffer.data() + used_;
    for (size_t i = 0; i < pieces.size(); ++i) std::memcpy(at + i * sizeof(T), pieces[i], sizeof(T));
    SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(device, at, bytes, cudaMemcpyHostToDevice, stream));
    used_ += room(bytes);
  }
  void end(cudaStream_t stream) { halves_[turn_].done.record(stream); }

 private:
  struct Half {
    PinnedBuffer<std::byte> buffer;
    Event done;
  };
  std::atomic<uint64_t>& waits_;
  Half halves_[2];
  int turn_ = 0;
  size_t used_ = 0;
};

// Scratch buffers only grow, geometrically: a resize frees, and cudaFree waits
// for the whole device (every session on it).
template <class T>
void grow(DeviceBuffer<T>& buffer, size_t count) {
  if (count > buffer.size()) buffer.resize(std::max(count, 2 * buffer.size()));
}

class DeviceScope {
 public:
  explicit DeviceScope(int device) { SLAMCAST_CUDA_CHECK(cudaSetDevice(device)); }
};

// What the host reads back of a pass, in pinned memory.
struct Readback {
  CollectCounters collect;
  uint32_t placement_failed;
  uint32_t selected;         // swap-out candidates / evictable blocks
  uint32_t map_failed;       // move_to_host: an entry was not where it should be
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
    pass_mark_.resize(capacity_);
    dirty_.resize(capacity_);
    // Every slot starts free (invalid key), unseen and clean.
    SLAMCAST_CUDA_CHECK(cudaMemsetAsync(slot_key_.data(), 0xff, slot_key_.bytes(), stream_));
    last_seen_.fill_zero(stream_);
    pass_mark_.fill_zero(stream_);
    dirty_.fill_zero(stream_);
    counters_.resize(1);
    tracking_.resize(1);
    tracking_.fill_zero(stream_);
    map_failed_.resize(1);
    map_failed_.fill_zero(stream_);
    int sm_count = 0;
    SLAMCAST_CUDA_CHECK(cudaDeviceGetAttribute(&sm_count, cudaDevAttrMultiProcessorCount, device_));
    icp_max_blocks_ = 2 * static_cast<unsigned>(std::max(sm_count, 1));
    icp_partials_.resize(static_cast<size_t>(icp_max_blocks_) * kIcpSums);
    selected_count_.resize(1);
    resize_candidate_lists(std::min(options.pool_blocks, kInitialCandidates));
    // The per-frame passes over the slots (swap-out, eviction) and their cub
    // scratch, for the whole pool: nothing is allocated in the frame loop.
    slot_blocks_.resize(capacity_);
    select_flags_.resize(capacity_);
    select_positions_.resize(capacity_);
    eviction_keys_.resize(capacity_);
    eviction_sorted_.resize(capacity_);
    size_t scan_bytes = 0, sort_bytes = 0;
    SLAMCAST_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(nullptr, scan_bytes, select_flags_.data(),
                                                      select_positions_.data(), capacity_, stream_.get()));
    SLAMCAST_CUDA_CHECK(cub::DeviceRadixSort::SortKeysDescending(nullptr, sort_bytes, eviction_keys_.data(),
                                                                 eviction_sorted_.data(), capacity_, 0, 64,
                                                                 stream_.get()));
    cub_scratch_.resize(std::max(scan_bytes, sort_bytes));
    read_slots_.resize(kReadChunk);
    readback_.reserve(1);
    tracking_readback_.reserve(1);
    fresh_readback_.reserve(kListReadback);
    host_readback_.reserve(kListReadback);
    slot_readback_.reserve(kListReadback);
    prefetch_.reserve(std::min(capacity_, kPrefetchBlocks));
    read_chunk_.reserve(kReadChunk);
    wait_stream();
  }
  ~CudaBackend() override {
    // Copies and kernels may still use the buffers freed below.
    cudaStreamSynchronize(stream_);
  }

  size_t pool_bytes() const override { return pool_.bytes(); }
  uint32_t slot_high_water() const override { return high_water_; }

  void upload_frame(const float* depth, const Rgb8* color, const Intrinsics& k) override {
    const DeviceScope scope(device_);
    intrinsics_ = k;
    const size_t n = static_cast<size_t>(k.width) * static_cast<size_t>(k.height);
    // Through pinned staging memory: DMA at full speed, and the caller's
    // buffers are free again when this returns. Nothing waits for the copies
    // here: the next readback on the stream does. The staging memory is
    // rewritten once the last frame's copies have left it.
    wait(frame_uploaded_);
    staging_depth_.reserve(n);
    std::memcpy(staging_depth_.data(), depth, n * sizeof(float));
    raw_depth_.resize(n);
    depth0_.resize(n);
    SLAMCAST_CUDA_CHECK(
        cudaMemcpyAsync(raw_depth_.data(), staging_depth_.data(), n * sizeof(float), cudaMemcpyHostToDevice, stream_));
    has_color_ = color != nullptr;
    if (color) {
      staging_color_.reserve(n);
      std::memcpy(staging_color_.data(), color, n * sizeof(Rgb8));
      color_.resize(n);
      SLAMCAST_CUDA_CHECK(
          cudaMemcpyAsync(color_.data(), staging_color_.data(), n * sizeof(Rgb8), cudaMemcpyHostToDevice, stream_));
    }
    frame_uploaded_.record(stream_);
    SLAMCAST_CUDA_CHECK(cudaMemsetAsync(&tracking_.data()->valid_pixels, 0, sizeof(uint32_t), stream_));
    range_filter_kernel<<<grid_for(n, kThreads), kThreads, 0, stream_>>>(
        raw_depth_.data(), static_cast<uint32_t>(n), volume_, depth0_.data(), &tracking_.data()->valid_pixels);
    SLAMCAST_CUDA_CHECK_LAUNCH();
    pyramid_ready_ = false;
  }

  // --- tracking -------------------------------------------------------------

  // Enqueued only: the frame's upload, which comes next, overlaps it.
  void raycast_reference(const Pose& reference_pose, const Intrinsics& k) override {
    const DeviceScope scope(device_);
    raycast_started_.record(stream_);
    cast_reference(reference_pose, k);
    raycast_done_.record(stream_);
  }

  // The pyramid, every step of the loop's schedule and the final quality sums
  // are enqueued at once; the steps after a failure or a level's convergence
  // exit on the device. One wait, for the outcome.
  TrackOutcome track(const TrackRequest& request, const Intrinsics& k) override {
    const DeviceScope scope(device_);
    icp_started_.record(stream_);
    build_pyramid();
    icp_start_kernel<<<1, 1, 0, stream_>>>(tracking_.data(), request.initial, k.width, k.height);
    SLAMCAST_CUDA_CHECK_LAUNCH();
    for (int level = kPyramidLevels - 1; level >= 0; --level) {
      for (int it = 0; it < request.loop.iterations[level]; ++it) launch_icp_step(request.loop, level, false);
    }
    launch_icp_step(request.loop, 0, true);
    icp_done_.record(stream_);
    SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(tracking_readback_.data(), tracking_.data(), sizeof(TrackingDevice),
                                        cudaMemcpyDeviceToHost, stream_));
    wait_stream();
    const TrackingDevice& t = *tracking_readback_.data();
    TrackOutcome out;
    out.reference_pixels = t.reference_pixels;
    out.valid_pixels = t.valid_pixels;
    out.loop = t.loop;
    std::copy_n(t.quality, kIcpSums, out.quality);
    float ms = 0.0f;
    SLAMCAST_CUDA_CHECK(cudaEventElapsedTime(&ms, raycast_started_.get(), raycast_done_.get()));
    out.raycast_ms = ms;
    SLAMCAST_CUDA_CHECK(cudaEventElapsedTime(&ms, icp_started_.get(), icp_done_.get()));
    out.icp_ms = ms;
    return out;
  }

  uint64_t host_waits() const override { return waits_.load(std::memory_order_relaxed); }

  // --- allocation -----------------------------------------------------------

  VisibleSummary collect_visible(const Pose& pose, uint32_t frame) override {
    const DeviceScope scope(device_);
    settle();
    const BandFrame band = BandFrame::make(pose, intrinsics_, volume_);
    const DepthView depth = depth_view();
    CollectCounters c{};
    for (;;) {
      counters_.fill_zero(stream_);
      if (++pass_ == 0) {  // the marks wrapped around: none may match a new pass
        pass_mark_.fill_zero(stream_);
        pass_ = 1;
      }
      const ResidentListing resident{pass_mark_.data(), pass_, last_seen_.data(), frame, visible_.data(),
                                     candidate_capacity_};
      collect_kernel<<<image_grid(depth.width, depth.height), dim3(kImageBlockX, kImageBlockY), 0, stream_>>>(
          depth, band, map_.view(), resident, candidates_.view(), candidate_list_.data(), candidate_capacity_,
          counters_.data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
      // Sized for a full list, the count read on the device: collection and
      // classification cost one wait. It also empties the candidate map of the
      // listed keys.
      classify_kernel<<<grid_for(candidate_capacity_, kThreads), kThreads, 0, stream_>>>(
          candidate_list_.data(), candidate_capacity_, map_.view(), candidates_.view(), fresh_list_.data(),
          host_list_.data(), counters_.data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
      // The counts with the first entries of both lists; only a frame with more
      // new or swapped-in blocks than that (the first frames) waits for a second
      // readback.
      const uint32_t listed = std::min(candidate_capacity_, kListReadback);
      SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(&readback_.data()->collect, counters_.data(), sizeof(CollectCounters),
                                          cudaMemcpyDeviceToHost, stream_));
      fresh_list_.download(fresh_readback_.data(), listed, stream_);
      host_list_.download(host_readback_.data(), listed, stream_);
      wait_stream();
      c = readback_.data()->collect;
      // visible_ takes the resident blocks, then the candidates.
      const bool lists_had_room = static_cast<uint64_t>(c.resident) + c.candidates <= candidate_capacity_;
      if (!c.overflow && lists_had_room) break;
      // Retry with twice the room, up to a frame's worth of pool: more blocks
      // than the pool holds cannot be placed.
      if (c.candidates > candidate_capacity_) {
        // The list ran out: the keys past its end are in the map but in no
        // list, so classification did not remove them, and left there they
        // would keep their blocks out of every later frame's list.
        candidates_.clear();
      } else if (lists_had_room && candidates_.reclaim_erased()) {
        // The map (not the list) ran out of room: erased slots may be what fills it.
        continue;
      }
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
    std::vector<BlockKey> fresh(c.fresh);
    std::vector<HostEntry> host(c.on_host);
    const uint32_t listed = std::min(candidate_capacity_, kListReadback);
    if (c.fresh > listed || c.on_host > listed) {
      fresh_list_.download(fresh.data(), fresh.size(), stream_);
      host_list_.download(host.data(), host.size(), stream_);
      wait_stream();
    } else {
      std::copy_n(fresh_readback_.data(), c.fresh, fresh.begin());
      std::copy_n(host_readback_.data(), c.on_host, host.begin());
    }
    // visible_: resident, then fresh (in the order of place_blocks' fresh slots),
    // then the blocks to swap in.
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
      stage_.begin(UploadStage::room(tail.size() * sizeof(VisibleEntry)));
      stage_.copy(visible_.data() + c.resident, tail.data(), tail.size(), stream_);
      stage_.end(stream_);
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

  // Asynchronous: integrate() (next on the stream, and what the pipeline calls
  // next) waits for it and checks the map updates; any other call settles it first.
  void place_blocks(std::span<const uint32_t> fresh_slots, std::span<const uint32_t> swap_slots,
                    std::span<const TsdfBlock* const> swap_data, std::span<const uint8_t> swap_dirty,
                    uint32_t frame) override {
    const DeviceScope scope(device_);
    const uint32_t n = static_cast<uint32_t>(fresh_slots.size() + swap_slots.size());
    if (n == 0) return;
    prefetch_valid_ = false;
    std::vector<uint32_t> slots(fresh_slots.begin(), fresh_slots.end());
    slots.insert(slots.end(), swap_slots.begin(), swap_slots.end());
    for (uint32_t s : slots) high_water_ = std::max(high_water_, s + 1);
    grow(place_slots_, n);
    grow(swap_dirty_, swap_dirty.size());
    grow(swap_data_, swap_data.size());
    // Swapped-in voxels go from host storage through the stage with the slots,
    // or when they are a great many in batches of kStageDataLimit (which bounds
    // the pinned memory per session), each waiting for its half of the stage.
    const size_t data_bytes = swap_data.size() * sizeof(TsdfBlock);
    const bool stage_data = data_bytes <= kStageDataLimit;
    stage_.begin(UploadStage::room(slots.size() * sizeof(uint32_t)) + UploadStage::room(swap_dirty.size()) +
                 (stage_data ? UploadStage::room(data_bytes) : 0));
    stage_.copy(place_slots_.data(), slots.data(), slots.size(), stream_);
    stage_.copy(swap_dirty_.data(), swap_dirty.data(), swap_dirty.size(), stream_);
    if (stage_data) stage_.gather(swap_data_.data(), swap_data, stream_);
    stage_.end(stream_);
    if (!stage_data) {
      constexpr size_t kBatch = kStageDataLimit / sizeof(TsdfBlock);
      for (size_t i = 0; i < swap_data.size(); i += kBatch) {
        const std::span<const TsdfBlock* const> batch = swap_data.subspan(i, std::min(kBatch, swap_data.size() - i));
        stage_.begin(UploadStage::room(batch.size() * sizeof(TsdfBlock)));
        stage_.gather(swap_data_.data() + i, batch, stream_);
        stage_.end(stream_);
      }
    }
    counters_.fill_zero(stream_);
    const uint32_t first = visible_count_ - n;
    place_kernel<<<grid_for(n, kThreads), kThreads, 0, stream_>>>(
        visible_.data(), first, place_slots_.data(), static_cast<uint32_t>(fresh_slots.size()), n, map_.view(),
        slot_key_.data(), last_seen_.data(), dirty_.data(), swap_dirty_.data(), frame, counters_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    fill_blocks_kernel<<<n, kThreads, 0, stream_>>>(place_slots_.data(), static_cast<uint32_t>(fresh_slots.size()), n,
                                                    swap_data_.data(), pool_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(&readback_.data()->placement_failed, &counters_.data()->failed,
                                        sizeof(uint32_t), cudaMemcpyDeviceToHost, stream_));
    placement_pending_ = true;
  }

  void discard_visible() override {
    visible_count_ = resident_count_;
    swap_in_.clear();
  }

  void integrate(const Pose& pose) override {
    const DeviceScope scope(device_);
    prefetch_valid_ = false;
    if (visible_count_ > 0) {
      IntegrationInputs in;
      in.depth = depth_view();
      in.color = has_color_ ? color_.data() : nullptr;
      in.intrinsics = intrinsics_;
      in.world_to_camera = pose.inverse();
      in.volume = volume_;
      integrate_started_.record(stream_);
      integrate_kernel<<<visible_count_, kBlockVoxels, 0, stream_>>>(visible_.data(), in, pool_.data(),
                                                                     dirty_.data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
      integrate_done_.record(stream_);
    }
    integrated_blocks_ = visible_count_;
    // No wait: swap_out_candidates() (next on the stream, and what the pipeline
    // calls next) waits for it and the placement before it.
  }

  double integration_ms() override {
    if (integrated_blocks_ == 0) return 0.0;
    wait(integrate_done_);
    float ms = 0.0f;
    SLAMCAST_CUDA_CHECK(cudaEventElapsedTime(&ms, integrate_started_.get(), integrate_done_.get()));
    return ms;
  }

  // --- swapping -------------------------------------------------------------

  // Selected, listed and their voxels written to pinned host memory (for the
  // read_blocks() that follows) on the device, then one readback.
  std::vector<SlotBlock> swap_out_candidates(const ViewFrustum& frustum, uint32_t frame, uint32_t frames) override {
    const DeviceScope scope(device_);
    prefetch_valid_ = false;
    if (high_water_ == 0) {
      settle();
      return {};
    }
    const uint32_t n = high_water_;
    swap_out_flags_kernel<<<grid_for(n, kThreads), kThreads, 0, stream_>>>(
        n, slot_key_.data(), last_seen_.data(), frustum, volume_.voxel_size, frame, frames, select_flags_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    size_t bytes = 0;
    SLAMCAST_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(nullptr, bytes, select_flags_.data(), select_positions_.data(),
                                                      n, stream_.get()));
    SLAMCAST_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(cub_scratch(bytes), bytes, select_flags_.data(),
                                                      select_positions_.data(), n, stream_.get()));
    scatter_selected_kernel<<<grid_for(n, kThreads), kThreads, 0, stream_>>>(
        n, select_flags_.data(), select_positions_.data(), slot_key_.data(), dirty_.data(), slot_blocks_.data(),
        selected_count_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    std::vector<SlotBlock> selected = read_selection(n);
    settle(true);  // the placement and integration before it are done too
    return selected;
  }

  // Only when the pool is full: the CPU's order (longest unseen, then highest
  // slot) by a device sort, then one readback.
  std::vector<SlotBlock> eviction_candidates(uint32_t count, uint32_t frame) override {
    const DeviceScope scope(device_);
    settle();
    prefetch_valid_ = false;
    const uint32_t n = high_water_;
    count = std::min(count, n);
    if (count == 0) return {};
    selected_count_.fill_zero(stream_);
    eviction_keys_kernel<<<grid_for(n, kThreads), kThreads, 0, stream_>>>(n, slot_key_.data(), last_seen_.data(),
                                                                          frame, eviction_keys_.data(),
                                                                          selected_count_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    size_t bytes = 0;
    SLAMCAST_CUDA_CHECK(cub::DeviceRadixSort::SortKeysDescending(nullptr, bytes, eviction_keys_.data(),
                                                                 eviction_sorted_.data(), n, 0, 64, stream_.get()));
    SLAMCAST_CUDA_CHECK(cub::DeviceRadixSort::SortKeysDescending(cub_scratch(bytes), bytes, eviction_keys_.data(),
                                                                 eviction_sorted_.data(), n, 0, 64, stream_.get()));
    eviction_list_kernel<<<grid_for(count, kThreads), kThreads, 0, stream_>>>(
        eviction_sorted_.data(), count, selected_count_.data(), slot_key_.data(), dirty_.data(), slot_blocks_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    return read_selection(count);
  }

  std::vector<SlotBlock> visible_blocks() override {
    const DeviceScope scope(device_);
    settle();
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
    settle();
    const Metadata m = download_metadata();
    std::vector<SlotBlock> out;
    for (uint32_t s = 0; s < high_water_; ++s) {
      if (BlockKey(m.keys[s]).valid() && m.dirty[s]) out.push_back({BlockKey(m.keys[s]), s, true});
    }
    return out;
  }

  void read_blocks(std::span<const uint32_t> slots, std::span<TsdfBlock* const> out) override {
    const DeviceScope scope(device_);
    settle();
    // The leading blocks that the last selection already wrote to host memory
    // (the pipeline reads exactly its swap-out list); used once.
    size_t done = 0;
    if (prefetch_valid_) {
      const size_t m = std::min(slots.size(), prefetched_slots_.size());
      while (done < m && slots[done] == prefetched_slots_[done]) ++done;
      for (size_t j = 0; j < done; ++j) std::memcpy(out[j], prefetch_.data() + j, sizeof(TsdfBlock));
      prefetch_valid_ = false;
    }
    for (size_t i = done; i < slots.size(); i += kReadChunk) {
      const uint32_t n = static_cast<uint32_t>(std::min(kReadChunk, slots.size() - i));
      stage_.begin(UploadStage::room(n * sizeof(uint32_t)));
      stage_.copy(read_slots_.data(), slots.data() + i, n, stream_);
      stage_.end(stream_);
      gather_blocks_kernel<<<n, kThreads, 0, stream_>>>(read_slots_.data(), n, pool_.data(),
                                                        read_chunk_.device_data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
      wait_stream();
      for (uint32_t j = 0; j < n; ++j) std::memcpy(out[i + j], read_chunk_.data() + j, sizeof(TsdfBlock));
    }
  }

  void clear_dirty(std::span<const uint32_t> slots) override { update_slots(slots, false); }
  void release_slots(std::span<const uint32_t> slots) override { update_slots(slots, true); }

  // One kernel on the stream, no wait: the next frame's allocation (same
  // stream) sees the entries; the host calls on the map come after
  // finish_map_updates(). A failure is reported by the next wait.
  void move_to_host(std::span<const SlotBlock> blocks, std::span<const uint32_t> host_values) override {
    const DeviceScope scope(device_);
    if (blocks.empty()) return;
    prefetch_valid_ = false;
    const size_t n = blocks.size();
    grow(move_blocks_, n);
    grow(move_values_, n);
    stage_.begin(UploadStage::room(n * sizeof(SlotBlock)) + UploadStage::room(n * sizeof(uint32_t)));
    stage_.copy(move_blocks_.data(), blocks.data(), n, stream_);
    stage_.copy(move_values_.data(), host_values.data(), n, stream_);
    stage_.end(stream_);
    move_to_host_kernel<<<grid_for(n, kThreads), kThreads, 0, stream_>>>(
        move_blocks_.data(), move_values_.data(), static_cast<uint32_t>(n), map_.view(), slot_key_.data(),
        dirty_.data(), map_failed_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(&readback_.data()->map_failed, map_failed_.data(), sizeof(uint32_t),
                                        cudaMemcpyDeviceToHost, stream_));
    map_updated_.record(stream_);
    map_update_pending_.store(true);
  }

  void finish_map_updates() override {
    const DeviceScope scope(device_);
    if (!map_update_pending_.load()) return;
    wait(map_updated_);
    check_map_updates();
  }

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
    wait_stream();  // `entries` is pageable host memory
    swap_in_.clear();
    visible_count_ = resident_count_ = static_cast<uint32_t>(entries.size());
  }

  // --- preview --------------------------------------------------------------

  // Its own buffers: a preview (any thread, with the storage lock) may run
  // while the owner thread tracks (without it).
  void raycast_image(const Pose& pose, const Intrinsics& k, RaycastImage& out) override {
    const DeviceScope scope(device_);
    settle();
    preview_ranges_.build(stream_, pose, k, volume_, nullptr, high_water_, slot_key_.data());
    const size_t n = static_cast<size_t>(k.width) * static_cast<size_t>(k.height);
    grow(preview_depth_, n);
    grow(preview_points_, n);
    grow(preview_normals_, n);
    grow(preview_color_, n);
    SLAMCAST_CUDA_CHECK(cudaMemsetAsync(preview_color_.data(), 0, n * sizeof(Rgb8), stream_));
    cast_rays_kernel<<<ray_grid(k.width, k.height), kRayBlock, 0, stream_>>>(
        model_view(), pose, k, preview_ranges_.near_z.data(), preview_ranges_.far_z.data(), preview_ranges_.tiles_x,
        preview_depth_.data(), preview_points_.data(), preview_color_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    preview_normals_kernel<<<image_grid(k.width, k.height), dim3(kImageBlockX, kImageBlockY), 0, stream_>>>(
        preview_points_.data(), preview_depth_.data(), k.width, k.height, pose, 8.0f * volume_.voxel_size,
        preview_normals_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    out.intrinsics = k;
    out.depth.resize(k.width, k.height, 0.0f);
    out.normal.resize(k.width, k.height, Vec3f{});
    out.color.resize(k.width, k.height, Rgb8{});
    preview_depth_.download(out.depth.data(), n, stream_);
    preview_normals_.download(out.normal.data(), n, stream_);
    preview_color_.download(out.color.data(), n, stream_);
    wait_stream();
  }

 private:
  // Raycasts the model at `pose` into the reference maps (the visible entries
  // of the last integrated frame bound the rays); the count of pixels with a
  // point and a normal goes to the tracking state.
  void cast_reference(const Pose& pose, const Intrinsics& k) {
    tracking_ranges_.build(stream_, pose, k, volume_, visible_.data(), visible_count_, slot_key_.data());
    const size_t n = static_cast<size_t>(k.width) * static_cast<size_t>(k.height);
    grow(ref_points_, n);
    grow(ref_normals_, n);
    grow(ref_depth_, n);
    grow(hit_depth_, n);
    cast_rays_kernel<<<ray_grid(k.width, k.height), kRayBlock, 0, stream_>>>(
        model_view(), pose, k, tracking_ranges_.near_z.data(), tracking_ranges_.far_z.data(), tracking_ranges_.tiles_x,
        hit_depth_.data(), ref_points_.data(), nullptr);
    SLAMCAST_CUDA_CHECK_LAUNCH();
    uint32_t* valid = &tracking_.data()->reference_pixels;
    SLAMCAST_CUDA_CHECK(cudaMemsetAsync(valid, 0, sizeof(uint32_t), stream_));
    reference_normals_kernel<<<image_grid(k.width, k.height), dim3(kImageBlockX, kImageBlockY), 0, stream_>>>(
        ref_points_.data(), hit_depth_.data(), k.width, k.height, pose.translation, 8.0f * volume_.voxel_size,
        ref_normals_.data(), ref_depth_.data(), valid);
    SLAMCAST_CUDA_CHECK_LAUNCH();
    reference_ = IcpReference{ref_points_.data(), ref_normals_.data(), ref_depth_.data(), k.width, k.height, k,
                              pose.inverse()};
  }

  void launch_icp_step(const IcpLoopOptions& loop, int level, bool quality) {
    const IcpImage image{tracking_depth(level), normals_[level].data(), intrinsics_.downsampled(level)};
    const size_t n = static_cast<size_t>(image.depth.width) * static_cast<size_t>(image.depth.height);
    const unsigned blocks = std::min<unsigned>(grid_for(n, kThreads), icp_max_blocks_);
    icp_step_kernel<<<blocks, kThreads, 0, stream_>>>(reference_, image, loop, level, quality, tracking_.data(),
                                                      icp_partials_.data());
    SLAMCAST_CUDA_CHECK_LAUNCH();
  }

  // Every host wait for the device goes through these (host_waits() counts them).
  void wait_stream() {
    waits_.fetch_add(1, std::memory_order_relaxed);
    stream_.synchronize();
    check_map_updates();
  }

  // After a wait that covers the last move_to_host(): its failure flag has arrived.
  void check_map_updates() {
    if (!map_update_pending_.exchange(false)) return;
    if (readback_.data()->map_failed) {
      throw_error(ErrorCode::kInternal, "fusion: a swapped-out block left the map");
    }
  }
  void wait(const Event& e) {
    if (e.wait_if_pending()) waits_.fetch_add(1, std::memory_order_relaxed);
  }

  struct Metadata {
    std::vector<uint64_t> keys;
    std::vector<uint32_t> last_seen;
    std::vector<uint8_t> dirty;
  };

  // Tile depth ranges of blocks for raycasting.
  struct TileRanges {
    int tiles_x = 0, tiles_y = 0;
    DeviceBuffer<float> near_z, far_z;

    // The listed entries (or every slot below `count` that holds a block).
    void build(cudaStream_t stream, const Pose& pose, const Intrinsics& k, const VolumeParams& volume,
               const VisibleEntry* entries, uint32_t count, const uint64_t* slot_key) {
      tiles_x = (k.width + kRangeTile - 1) / kRangeTile;
      tiles_y = (k.height + kRangeTile - 1) / kRangeTile;
      const size_t tiles = static_cast<size_t>(tiles_x) * static_cast<size_t>(tiles_y);
      grow(near_z, tiles);
      grow(far_z, tiles);
      // Near: bytes 0x7f, i.e. 3.4e38 (larger than any depth; memset cannot write
      // +inf); far: 0. A tile no block covers keeps near > far and casts no ray.
      SLAMCAST_CUDA_CHECK(cudaMemsetAsync(near_z.data(), 0x7f, tiles * sizeof(float), stream));
      SLAMCAST_CUDA_CHECK(cudaMemsetAsync(far_z.data(), 0, tiles * sizeof(float), stream));
      if (count > 0) {
        footprint_kernel<<<grid_for(count, kThreads), kThreads, 0, stream>>>(
            entries, count, slot_key, pose.inverse(), k, volume, tiles_x, tiles_y, near_z.data(), far_z.data());
        SLAMCAST_CUDA_CHECK_LAUNCH();
      }
    }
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

  // Waits for an asynchronous placement (unless the caller just synchronised
  // the stream) and checks its map updates.
  void settle(bool synchronised = false) {
    if (!placement_pending_) return;
    if (!synchronised) wait_stream();
    placement_pending_ = false;
    if (readback_.data()->placement_failed) {
      throw_error(ErrorCode::kInternal, "fusion: a block map update failed although room was reserved");
    }
  }

  void* cub_scratch(size_t bytes) {
    grow(cub_scratch_, bytes);
    return cub_scratch_.data();
  }

  // The selection pass's blocks (at most `bound`, the first *selected_count_ of
  // slot_blocks_): their voxels go to pinned memory on the device (the first
  // kPrefetchBlocks), the count and the first kListReadback entries come back
  // in one transfer.
  std::vector<SlotBlock> read_selection(uint32_t bound) {
    const uint32_t prefetch = std::min<uint32_t>(bound, static_cast<uint32_t>(prefetch_.capacity()));
    if (prefetch > 0) {
      prefetch_blocks_kernel<<<std::min<uint32_t>(prefetch, kPrefetchGrid), kThreads, 0, stream_>>>(
          slot_blocks_.data(), selected_count_.data(), prefetch, pool_.data(), prefetch_.device_data());
      SLAMCAST_CUDA_CHECK_LAUNCH();
    }
    const uint32_t listed = std::min(bound, kListReadback);
    SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(&readback_.data()->selected, selected_count_.data(), sizeof(uint32_t),
                                        cudaMemcpyDeviceToHost, stream_));
    slot_blocks_.download(slot_readback_.data(), listed, stream_);
    wait_stream();
    const uint32_t count = std::min(readback_.data()->selected, bound);
    std::vector<SlotBlock> out(count);
    if (count > listed) {
      slot_blocks_.download(out.data(), count, stream_);
      wait_stream();
    } else {
      std::copy_n(slot_readback_.data(), count, out.begin());
    }
    prefetched_slots_.resize(std::min(count, prefetch));
    for (size_t i = 0; i < prefetched_slots_.size(); ++i) prefetched_slots_[i] = out[i].slot;
    prefetch_valid_ = true;
    return out;
  }

  Metadata download_metadata() {
    Metadata m;
    m.keys.resize(high_water_);
    m.last_seen.resize(high_water_);
    m.dirty.resize(high_water_);
    slot_key_.download(m.keys.data(), high_water_, stream_);
    last_seen_.download(m.last_seen.data(), high_water_, stream_);
    dirty_.download(m.dirty.data(), high_water_, stream_);
    wait_stream();
    return m;
  }

  // No wait: later work on the stream (the only reader of the metadata) runs after it.
  void update_slots(std::span<const uint32_t> slots, bool release) {
    const DeviceScope scope(device_);
    if (slots.empty()) return;
    if (release) prefetch_valid_ = false;
    grow(update_slots_, slots.size());
    stage_.begin(UploadStage::room(slots.size() * sizeof(uint32_t)));
    stage_.copy(update_slots_.data(), slots.data(), slots.size(), stream_);
    stage_.end(stream_);
    release_kernel<<<grid_for(slots.size(), kThreads), kThreads, 0, stream_>>>(
        update_slots_.data(), static_cast<uint32_t>(slots.size()), slot_key_.data(), dirty_.data(), release);
    SLAMCAST_CUDA_CHECK_LAUNCH();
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

  int device_;
  DeviceScope scope_;
  std::atomic<uint64_t> waits_{0};
  VolumeParams volume_;
  BlockMap& map_;
  uint32_t capacity_;
  cuda::Stream stream_;
  DeviceBuffer<TsdfBlock> pool_;
  // Per slot.
  DeviceBuffer<uint64_t> slot_key_;
  DeviceBuffer<uint32_t> last_seen_;
  DeviceBuffer<uint32_t> pass_mark_;  // allocation passes (collect_kernel)
  DeviceBuffer<uint8_t> dirty_;
  uint32_t high_water_ = 0;

  Intrinsics intrinsics_;
  DeviceBuffer<float> raw_depth_, depth0_;  // as uploaded, range-filtered
  DeviceBuffer<Rgb8> color_;
  PinnedBuffer<float> staging_depth_;
  PinnedBuffer<Rgb8> staging_color_;
  Event frame_uploaded_;
  bool has_color_ = false;
  DeviceBuffer<float> pyramid_[kPyramidLevels];
  DeviceBuffer<Vec3f> normals_[kPyramidLevels];
  bool pyramid_ready_ = false;

  // Host -> device arrays of the calls under the storage lock.
  UploadStage stage_{waits_};
  PinnedBuffer<Readback> readback_;

  // Allocation.
  CandidateMap candidates_;
  uint32_t candidate_capacity_ = 0;
  uint32_t pass_ = 0;
  DeviceBuffer<BlockKey> candidate_list_, fresh_list_;
  DeviceBuffer<HostEntry> host_list_;
  PinnedBuffer<BlockKey> fresh_readback_;
  PinnedBuffer<HostEntry> host_readback_;
  DeviceBuffer<VisibleEntry> visible_;
  uint32_t resident_count_ = 0, visible_count_ = 0;
  std::vector<HostBlockRef> swap_in_;
  DeviceBuffer<CollectCounters> counters_;
  bool placement_pending_ = false;
  DeviceBuffer<uint32_t> place_slots_, read_slots_, update_slots_;
  DeviceBuffer<uint8_t> swap_dirty_;
  DeviceBuffer<SlotBlock> move_blocks_;
  DeviceBuffer<uint32_t> move_values_, map_failed_;
  Event map_updated_;
  std::atomic<bool> map_update_pending_{false};
  DeviceBuffer<TsdfBlock> swap_data_;

  // Swap-out and eviction selection.
  DeviceBuffer<uint32_t> select_flags_, select_positions_, selected_count_;
  DeviceBuffer<uint64_t> eviction_keys_, eviction_sorted_;
  DeviceBuffer<std::byte> cub_scratch_;
  DeviceBuffer<SlotBlock> slot_blocks_;
  PinnedBuffer<SlotBlock> slot_readback_;
  // Voxels of the last selection's first blocks, written by the device.
  PinnedBuffer<TsdfBlock> prefetch_;
  std::vector<uint32_t> prefetched_slots_;
  bool prefetch_valid_ = false;
  PinnedBuffer<TsdfBlock> read_chunk_;

  // Tracking.
  DeviceBuffer<Vec3f> ref_points_, ref_normals_;
  DeviceBuffer<float> ref_depth_, hit_depth_;
  DeviceBuffer<TrackingDevice> tracking_;
  PinnedBuffer<TrackingDevice> tracking_readback_;
  DeviceBuffer<double> icp_partials_;  // per block of a step kernel
  unsigned icp_max_blocks_ = 0;
  IcpReference reference_;
  TileRanges tracking_ranges_;
  Event raycast_started_{true}, raycast_done_{true}, icp_started_{true}, icp_done_{true};
  Event integrate_started_{true}, integrate_done_{true};
  uint32_t integrated_blocks_ = 0;

  // Preview.
  TileRanges preview_ranges_;
  DeviceBuffer<float> preview_depth_;
  DeviceBuffer<Vec3f> preview_points_, preview_normals_;
  DeviceBuffer<Rgb8> preview_color_;
};

}  // namespace

void select_cuda_device(int device) { SLAMCAST_CUDA_CHECK(cudaSetDevice(device)); }

std::unique_ptr<Backend> make_cuda_backend(const FusionOptions& options, BlockMap& map) {
  return std::make_unique<CudaBackend>(options, map);
}

}  // namespace slamcast::fusion::detail
