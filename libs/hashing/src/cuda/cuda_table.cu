// The CUDA backend: bulk calls copy host arrays to the device, run one kernel
// over them (one thread per key) and copy the statuses back; device-pointer
// calls launch the kernel asynchronously. Growth is a rebuild kernel into a
// larger table under the exclusive host gate.

#include "cuda/cuda_table.h"

#include <cuda_runtime.h>

#include <algorithm>
#include <array>
#include <mutex>
#include <random>
#include <vector>

#include "cuda/kernels.cuh"
#include "gate.h"
#include "growth.h"
#include "slamcast/core/cuda/check.cuh"
#include "slamcast/core/error.h"
#include "storage.h"
#include "validate.h"

namespace slamcast::hashing::detail {
namespace {

using kernels::kBlock;

unsigned grid(uint64_t n) { return static_cast<unsigned>((n + kBlock - 1) / kBlock); }

// Device memory for one call, allocated and freed in stream order.
template <class T>
class Scratch {
 public:
  Scratch(size_t n, cudaStream_t stream) : stream_(stream) {
    if (n > 0) SLAMCAST_CUDA_CHECK(cudaMallocAsync(reinterpret_cast<void**>(&ptr_), n * sizeof(T), stream));
  }
  ~Scratch() {
    if (ptr_) cudaFreeAsync(ptr_, stream_);
  }
  Scratch(const Scratch&) = delete;
  Scratch& operator=(const Scratch&) = delete;
  T* get() const { return ptr_; }
  void upload(const T* host, size_t n) {
    if (n > 0) SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(ptr_, host, n * sizeof(T), cudaMemcpyHostToDevice, stream_));
  }
  void download(T* host, size_t n) const {
    if (n > 0) SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(host, ptr_, n * sizeof(T), cudaMemcpyDeviceToHost, stream_));
  }
  void zero(size_t n) { SLAMCAST_CUDA_CHECK(cudaMemsetAsync(ptr_, 0, n * sizeof(T), stream_)); }

 private:
  T* ptr_ = nullptr;
  cudaStream_t stream_;
};

void sync(cudaStream_t s) { SLAMCAST_CUDA_CHECK(cudaStreamSynchronize(s)); }

template <class V, class Core>
class CudaTable final : public TableImpl<V> {
  using Geo = Geometry<Core>;

 public:
  explicit CudaTable(const TableOptions& options) : options_(options), rng_(options.seed) {
    SLAMCAST_CUDA_CHECK(cudaMalloc(&counters_, kCounters * sizeof(uint64_t)));
    SLAMCAST_CUDA_CHECK(cudaMemset(counters_, 0, kCounters * sizeof(uint64_t)));
    storage_ = make_storage(Geo::buckets_for(options.capacity));
  }
  ~CudaTable() override {
    cudaDeviceSynchronize();
    cudaFree(counters_);
  }

  const TableOptions& options() const override { return options_; }
  size_t size() const override { return read_counters()[kSizeCounter]; }
  size_t capacity() const override {
    SharedGuard guard(gate_);
    return slots_now();
  }
  size_t memory_bytes() const override {
    SharedGuard guard(gate_);
    size_t bytes = kCounters * sizeof(uint64_t);
    for (const BufferSpec& b : Geo::buffers(storage_.buckets)) bytes += b.bytes;
    return bytes;
  }
  uint64_t bucket_of(uint64_t key) const override {
    SharedGuard guard(gate_);
    return storage_.core.home(hash_key(key));
  }

  void upsert(UpsertMode mode, const uint64_t* keys, const V* values, size_t n, Status* status) override {
    reclaim_if_crowded();
    run_growing(n, keys, values, nullptr, status, nullptr,
                [&](Core core, const uint64_t* k, const V* v, size_t m, Status* s, const OpKind*, V*, uint64_t* f,
                    cudaStream_t stream) { launch_upsert(mode, core, k, v, m, s, f, stream); });
  }

  void erase(const uint64_t* keys, size_t n, Status* status) override {
    uint64_t gen;
    run_host(n, keys, nullptr, nullptr, status, nullptr, gen,
             [&](Core core, const uint64_t* k, const V*, size_t m, Status* s, const OpKind*, V*, uint64_t*,
                 cudaStream_t stream) {
               kernels::erase<<<grid(m), kBlock, 0, stream>>>(core, k, m, s, counters_);
               SLAMCAST_CUDA_CHECK_LAUNCH();
             });
  }

  void find(const uint64_t* keys, size_t n, Status* status, V* values) const override {
    uint64_t gen;
    const_cast<CudaTable*>(this)->run_host(
        n, keys, nullptr, nullptr, status, values, gen,
        [&](Core core, const uint64_t* k, const V*, size_t m, Status* s, const OpKind*, V* found, uint64_t*,
            cudaStream_t stream) {
          kernels::find<<<grid(m), kBlock, 0, stream>>>(core, k, m, s, found);
          SLAMCAST_CUDA_CHECK_LAUNCH();
        });
  }

  void apply(const OpKind* kinds, const uint64_t* keys, const V* values, size_t n, Status* status,
             V* found) override {
    reclaim_if_crowded();
    run_growing(n, keys, values, kinds, status, found,
                [&](Core core, const uint64_t* k, const V* v, size_t m, Status* s, const OpKind* kd, V* fd,
                    uint64_t* f, cudaStream_t stream) {
                  kernels::apply<<<grid(m), kBlock, 0, stream>>>(core, kd, k, v, m, s, fd, counters_, f);
                  SLAMCAST_CUDA_CHECK_LAUNCH();
                });
  }

  size_t extract(size_t n, ExtractOrder order, uint64_t* keys, V* values) override {
    if (n == 0) return 0;
    SharedGuard guard(gate_);
    const cudaStream_t stream = cudaStreamPerThread;
    Scratch<uint64_t> out_keys(n, stream);
    Scratch<V> out_values(kHasValues<V> && values ? n : 0, stream);
    const size_t got = extract_into(n, order, out_keys.get(), out_values.get(), stream);
    out_keys.download(keys, got);
    if (kHasValues<V> && values) out_values.download(values, got);
    sync(stream);
    return got;
  }

  void for_each(const std::function<void(uint64_t, V)>& fn) const override {
    HostCopy copy = snapshot();
    for (uint64_t pos = 0; pos < copy.core.slot_count(); ++pos) {
      uint64_t k;
      V v{};
      if (Geo::read_quiescent(copy.core, pos, k, v)) fn(k, v);
    }
  }

  void clear() override {
    ExclusiveGuard guard(gate_);
    SLAMCAST_CUDA_CHECK(cudaDeviceSynchronize());
    fill(storage_);
    SLAMCAST_CUDA_CHECK(cudaMemset(counters_, 0, kCounters * sizeof(uint64_t)));
    SLAMCAST_CUDA_CHECK(cudaDeviceSynchronize());
    cursor_ = 0;
    ++generation_;
  }

  void rehash(size_t capacity) override {
    ExclusiveGuard guard(gate_);
    rebuild(std::max(capacity, size()), true);
  }

  bool reclaim_erased() override {
    ExclusiveGuard guard(gate_);
    return erased_now() > 0 && rebuild(slots_now(), options_.grow);
  }

  ValidationReport validate() const override {
    HostCopy copy = snapshot();
    return validate_core(copy.core, copy.size, counts_erased(copy.core) ? copy.erased : kUntracked);
  }

  Status upsert_one(UpsertMode mode, uint64_t key, V value) override {
    Status s;
    upsert(mode, &key, &value, 1, &s);
    return s;
  }
  Status erase_one(uint64_t key) override {
    Status s;
    erase(&key, 1, &s);
    return s;
  }
  Status find_one(uint64_t key, V* value) const override {
    Status s;
    find(&key, 1, &s, value);
    return s;
  }

  BucketCore<V> bucket_core() const override { return layout_view<BucketCore>(storage_.core); }
  PaperCore<V> paper_core() const override { return layout_view<PaperCore>(storage_.core); }
  uint64_t* view_counters() const override { return counters_; }

  void upsert_device(UpsertMode mode, const uint64_t* keys, const V* values, size_t n, Status* status,
                     CUstream_st* stream) override {
    if (n == 0) return;
    SharedGuard guard(gate_);
    launch_upsert(mode, storage_.core, keys, values, n, status, nullptr, stream);
  }
  void erase_device(const uint64_t* keys, size_t n, Status* status, CUstream_st* stream) override {
    if (n == 0) return;
    SharedGuard guard(gate_);
    kernels::erase<<<grid(n), kBlock, 0, stream>>>(storage_.core, keys, n, status, counters_);
    SLAMCAST_CUDA_CHECK_LAUNCH();
  }
  void find_device(const uint64_t* keys, size_t n, Status* status, V* values, CUstream_st* stream) const override {
    if (n == 0) return;
    SharedGuard guard(gate_);
    kernels::find<<<grid(n), kBlock, 0, stream>>>(storage_.core, keys, n, status, values);
    SLAMCAST_CUDA_CHECK_LAUNCH();
  }
  size_t extract_device(size_t n, ExtractOrder order, uint64_t* keys, V* values, CUstream_st* stream) override {
    if (n == 0) return 0;
    SharedGuard guard(gate_);
    return extract_into(n, order, keys, values, stream);
  }

 private:
  // Callers hold the gate.
  size_t slots_now() const { return Geo::slots(storage_.buckets); }

  // Lock-free bucket tables: removals leave erased slots that rebuilds reclaim.
  bool reclaims_erased() const {
    return options_.layout == Layout::kBuckets && options_.insertion == Insertion::kLockFree;
  }

  // The counters (view.h) as the device has them now, negative sizes as 0.
  std::array<size_t, kCounters> read_counters(cudaStream_t stream = cudaStreamPerThread) const {
    uint64_t c[kCounters] = {};
    SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(c, counters_, sizeof c, cudaMemcpyDeviceToHost, stream));
    sync(stream);
    std::array<size_t, kCounters> out{};
    for (int i = 0; i < kCounters; ++i) out[i] = static_cast<int64_t>(c[i]) > 0 ? c[i] : 0;
    return out;
  }
  // Erased slots waiting for a rebuild (lock-free tables; 0 otherwise).
  size_t erased_now() const { return read_counters()[kErasedCounter]; }

  struct Storage {
    std::array<void*, kBuffers> ptrs{};
    uint64_t buckets = 0;
    Core core{};
    Storage() = default;
    Storage(Storage&& o) noexcept : ptrs(std::exchange(o.ptrs, {})), buckets(o.buckets), core(o.core) {}
    Storage& operator=(Storage&& o) noexcept {
      if (this != &o) {
        release();
        ptrs = std::exchange(o.ptrs, {});
        buckets = o.buckets;
        core = o.core;
      }
      return *this;
    }
    ~Storage() { release(); }
    void release() {
      for (void*& p : ptrs) {
        if (p) cudaFree(p);
        p = nullptr;
      }
    }
  };

  struct HostCopy {
    std::array<std::vector<uint64_t>, kBuffers> buffers;
    Core core{};
    size_t size = 0;
    size_t erased = 0;
  };

  Storage make_storage(uint64_t buckets) {
    Storage s;
    s.buckets = buckets;
    const auto specs = Geo::buffers(buckets);
    for (int i = 0; i < kBuffers; ++i) {
      SLAMCAST_CUDA_CHECK(cudaMalloc(&s.ptrs[i], std::max<size_t>(specs[i].bytes, 256)));
    }
    s.core = Geo::bind(s.ptrs, buckets, options_.insertion);
    fill(s);
    SLAMCAST_CUDA_CHECK(cudaDeviceSynchronize());
    return s;
  }

  void fill(Storage& s) {
    const auto specs = Geo::buffers(s.buckets);
    for (int i = 0; i < kBuffers; ++i) {
      if (specs[i].bytes) SLAMCAST_CUDA_CHECK(cudaMemset(s.ptrs[i], specs[i].fill, specs[i].bytes));
    }
  }

  // Every buffer on the host, taken while no operation runs.
  HostCopy snapshot() const {
    ExclusiveGuard guard(gate_);
    SLAMCAST_CUDA_CHECK(cudaDeviceSynchronize());
    HostCopy copy;
    const auto specs = Geo::buffers(storage_.buckets);
    BufferPointers ptrs{};
    for (int i = 0; i < kBuffers; ++i) {
      copy.buffers[i].resize((specs[i].bytes + 7) / 8 + 1);
      if (specs[i].bytes) {
        SLAMCAST_CUDA_CHECK(cudaMemcpy(copy.buffers[i].data(), storage_.ptrs[i], specs[i].bytes, cudaMemcpyDeviceToHost));
      }
      ptrs[i] = copy.buffers[i].data();
    }
    copy.core = Geo::bind(ptrs, storage_.buckets, options_.insertion);
    uint64_t c[kCounters] = {};
    SLAMCAST_CUDA_CHECK(cudaMemcpy(c, counters_, sizeof c, cudaMemcpyDeviceToHost));
    copy.size = c[kSizeCounter];
    copy.erased = c[kErasedCounter];
    return copy;
  }

  void launch_upsert(UpsertMode mode, Core core, const uint64_t* keys, const V* values, size_t n, Status* status,
                     uint64_t* full, cudaStream_t stream) {
    switch (mode) {
      case UpsertMode::kInsert:
        kernels::upsert<Core, V, UpsertMode::kInsert><<<grid(n), kBlock, 0, stream>>>(core, keys, values, n, status,
                                                                                       counters_, full);
        break;
      case UpsertMode::kInsertOrAssign:
        kernels::upsert<Core, V, UpsertMode::kInsertOrAssign>
            <<<grid(n), kBlock, 0, stream>>>(core, keys, values, n, status, counters_, full);
        break;
      case UpsertMode::kAssign:
        kernels::upsert<Core, V, UpsertMode::kAssign><<<grid(n), kBlock, 0, stream>>>(core, keys, values, n, status,
                                                                                       counters_, full);
        break;
    }
    SLAMCAST_CUDA_CHECK_LAUNCH();
  }

  // run_host, then, while keys got kFull and grow() can make room: grow (or
  // rebuild at the same size) and run those keys again (their finds, if any,
  // found nothing to return).
  template <class Launch>
  void run_growing(size_t n, const uint64_t* keys, const V* values, const OpKind* kinds, Status* status, V* found,
                   const Launch& launch) {
    uint64_t gen = 0;
    uint64_t full = run_host(n, keys, values, kinds, status, found, gen, launch);
    while (full > 0) {
      if (!grow(gen, full)) return;
      std::vector<size_t> idx;
      for (size_t i = 0; i < n; ++i) {
        if (status[i] == Status::kFull) idx.push_back(i);
      }
      std::vector<uint64_t> k(idx.size());
      std::vector<V> v(idx.size());
      std::vector<OpKind> kd(kinds ? idx.size() : 0);
      std::vector<Status> s(idx.size());
      for (size_t j = 0; j < idx.size(); ++j) {
        k[j] = keys[idx[j]];
        if (values) v[j] = values[idx[j]];
        if (kinds) kd[j] = kinds[idx[j]];
      }
      full = run_host(idx.size(), k.data(), values ? v.data() : nullptr, kinds ? kd.data() : nullptr, s.data(), nullptr,
                      gen, launch);
      for (size_t j = 0; j < idx.size(); ++j) status[idx[j]] = s[j];
    }
  }

  // Copies the host arrays to the device, runs `launch` on them under the
  // shared gate, copies statuses (and found values) back. Returns the number
  // of kFull results; `gen` the generation the call ran on.
  template <class Launch>
  uint64_t run_host(size_t n, const uint64_t* keys, const V* values, const OpKind* kinds, Status* status, V* found,
                    uint64_t& gen, const Launch& launch) {
    if (n == 0) return 0;
    SharedGuard guard(gate_);
    gen = generation_;
    const cudaStream_t stream = cudaStreamPerThread;
    Scratch<uint64_t> d_keys(n, stream), d_full(1, stream);
    Scratch<V> d_values(kHasValues<V> && values ? n : 0, stream), d_found(kHasValues<V> && found ? n : 0, stream);
    Scratch<OpKind> d_kinds(kinds ? n : 0, stream);
    Scratch<Status> d_status(n, stream);
    d_keys.upload(keys, n);
    if (kHasValues<V> && values) d_values.upload(values, n);
    if (kinds) d_kinds.upload(kinds, n);
    d_full.zero(1);
    launch(storage_.core, d_keys.get(), d_values.get(), n, d_status.get(), d_kinds.get(), d_found.get(), d_full.get(),
           stream);
    d_status.download(status, n);
    if (kHasValues<V> && found) d_found.download(found, n);
    uint64_t full = 0;
    d_full.download(&full, 1);
    sync(stream);
    return full;
  }

  // Shared gate held. Removes up to n keys into device arrays; returns how
  // many, packed at the front.
  size_t extract_into(size_t n, ExtractOrder order, uint64_t* out_keys, V* out_values, cudaStream_t stream) {
    const Core core = storage_.core;
    const uint64_t positions = core.slot_count();
    uint64_t start;
    {
      std::lock_guard lock(rng_mutex_);
      start = order == ExtractOrder::kRandom ? rng_() % positions : cursor_ % positions;
    }
    if constexpr (std::is_same_v<Core, BucketCore<V>>) start -= start % Core::kSlots;  // coalesced reads
    Scratch<uint64_t> tickets(2, stream);
    const uint64_t live = read_counters(stream)[kSizeCounter];
    size_t written = 0, holes = 0;
    uint64_t scanned = 0;
    while (written - holes < n && scanned < positions) {
      if (holes > 0 && n - written < n - (written - holes)) {
        written = compact(out_keys, out_values, written, stream);
        holes = 0;
      }
      const uint64_t need = n - written;
      const double per_key = static_cast<double>(positions) / static_cast<double>(std::max<uint64_t>(live, 1));
      const uint64_t window =
          std::min<uint64_t>(positions - scanned, static_cast<uint64_t>(static_cast<double>(need) * per_key * 1.25) + 65536);
      tickets.zero(2);
      kernels::extract<<<grid(window), kBlock, 0, stream>>>(core, (start + scanned) % positions, window, positions, need,
                                                          out_keys + written,
                                                          out_values ? out_values + written : nullptr, tickets.get(),
                                                          counters_);
      SLAMCAST_CUDA_CHECK_LAUNCH();
      uint64_t c[2];
      tickets.download(c, 2);
      sync(stream);
      written += std::min<uint64_t>(c[0], need);
      holes += c[1];
      scanned += window;
    }
    if (holes > 0) written = compact(out_keys, out_values, written, stream);
    {
      std::lock_guard lock(rng_mutex_);
      cursor_ = (start + scanned) % positions;
    }
    return written;
  }

  // Packs out[0, n) without holes; returns the number kept.
  size_t compact(uint64_t* keys, V* values, size_t n, cudaStream_t stream) {
    Scratch<uint64_t> tmp_keys(n, stream), count(1, stream);
    Scratch<V> tmp_values(values ? n : 0, stream);
    count.zero(1);
    kernels::compact<<<grid(n), kBlock, 0, stream>>>(keys, values, n, tmp_keys.get(), tmp_values.get(), count.get());
    SLAMCAST_CUDA_CHECK_LAUNCH();
    uint64_t kept = 0;
    count.download(&kept, 1);
    sync(stream);
    SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(keys, tmp_keys.get(), kept * sizeof(uint64_t), cudaMemcpyDeviceToDevice, stream));
    if (values) SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(values, tmp_values.get(), kept * sizeof(V), cudaMemcpyDeviceToDevice, stream));
    sync(stream);
    return kept;
  }

  // As the CPU backend's grow(): grows (or rebuilds at the same size) unless
  // another thread did since generation `observed`; with growth off only a
  // table with erased slots is rebuilt, at its size. False when nothing can make room.
  bool grow(uint64_t observed, size_t pending) {
    // Counts are exact only under the exclusive gate (concurrent calls add
    // theirs when they finish a chunk); tables that never reclaim skip it.
    if (!options_.grow && !reclaims_erased()) return false;
    ExclusiveGuard guard(gate_);
    if (generation_ != observed) return true;
    const std::array<size_t, kCounters> c = read_counters();
    if (!options_.grow) return c[kErasedCounter] > 0 && rebuild(slots_now(), false);
    const size_t target = next_capacity(slots_now(), c[kSizeCounter], pending, c[kErasedCounter]);
    if (Geo::slots(Geo::buckets_for(target)) > std::max(options_.max_capacity, slots_now())) return false;
    return rebuild(target, true);
  }

  // Host insertions: rebuild at the same size first when erased slots crowd a
  // lock-free table (growth.h).
  void reclaim_if_crowded() {
    uint64_t gen;
    {
      SharedGuard guard(gate_);
      if (!counts_erased(storage_.core)) return;
      const std::array<size_t, kCounters> c = read_counters();
      if (!crowded_by_erased(slots_now(), c[kSizeCounter], c[kErasedCounter])) return;
      gen = generation_;
    }
    ExclusiveGuard guard(gate_);
    if (generation_ == gen) rebuild(slots_now(), options_.grow);
  }

  // Exclusive gate held: moves every key into a table of at least `slots`
  // slots, doubling until all fit (when `may_double`).
  bool rebuild(size_t slots, bool may_double) {
    SLAMCAST_CUDA_CHECK(cudaDeviceSynchronize());
    const Core old = storage_.core;
    for (uint64_t buckets = Geo::buckets_for(slots);; buckets *= 2) {
      if (buckets != Geo::buckets_for(slots) && !may_double) return false;
      if (Geo::slots(buckets) > std::max(options_.max_capacity, slots_now())) return false;
      Storage fresh = make_storage(buckets);
      uint64_t* flags;  // [0] moved, [1] (erased: unused), [2] failed
      SLAMCAST_CUDA_CHECK(cudaMalloc(&flags, 3 * sizeof(uint64_t)));
      SLAMCAST_CUDA_CHECK(cudaMemset(flags, 0, 3 * sizeof(uint64_t)));
      kernels::rebuild<Core, V><<<grid(old.slot_count()), kBlock>>>(old, fresh.core, flags, flags + 2);
      SLAMCAST_CUDA_CHECK_LAUNCH();
      uint64_t h[3];
      SLAMCAST_CUDA_CHECK(cudaMemcpy(h, flags, sizeof h, cudaMemcpyDeviceToHost));
      cudaFree(flags);
      if (h[2]) continue;
      storage_ = std::move(fresh);
      const uint64_t counts[kCounters] = {h[0], 0};  // no erased slot in the new table
      SLAMCAST_CUDA_CHECK(cudaMemcpy(counters_, counts, sizeof counts, cudaMemcpyHostToDevice));
      ++generation_;
      return true;
    }
  }

  TableOptions options_;
  mutable Gate gate_;
  Storage storage_;
  uint64_t* counters_ = nullptr;  // device, kCounters words (view.h): kept by the kernels and views
  std::atomic<uint64_t> generation_{0};
  std::mutex rng_mutex_;
  std::mt19937_64 rng_;
  uint64_t cursor_ = 0;
};

}  // namespace

template <class V>
std::unique_ptr<TableImpl<V>> make_cuda_table(const TableOptions& options) {
  if (options.layout == Layout::kPaper) return std::make_unique<CudaTable<V, PaperCore<V>>>(options);
  return std::make_unique<CudaTable<V, BucketCore<V>>>(options);
}

template std::unique_ptr<TableImpl<NoValue>> make_cuda_table(const TableOptions&);
template std::unique_ptr<TableImpl<uint32_t>> make_cuda_table(const TableOptions&);
template std::unique_ptr<TableImpl<uint64_t>> make_cuda_table(const TableOptions&);

}  // namespace slamcast::hashing::detail
