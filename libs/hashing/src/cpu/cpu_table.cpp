// The CPU backend: the shared algorithm on slamcast::ThreadPool, with
// std::atomic_ref atomics. Bulk calls prefetch the home buckets of the keys a
// few steps ahead; single-key calls run on the calling thread.

#include "cpu/cpu_table.h"

#include <sys/mman.h>

#include <cstdlib>
#include <cstring>
#include <mutex>
#include <random>
#include <vector>

#include "gate.h"
#include "growth.h"
#include "slamcast/core/error.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/hashing/view.h"
#include "storage.h"
#include "validate.h"

namespace slamcast::hashing::detail {
namespace {

constexpr size_t kGrain = 2048;    // keys per parallel_for chunk
constexpr size_t kAhead = 8;       // keys between a prefetch and its use
constexpr size_t kSerialExtract = 16384;

struct FreeDeleter {
  void operator()(void* p) const { std::free(p); }
};
using HostBuffer = std::unique_ptr<void, FreeDeleter>;

// A table buffer of `bytes` (all of it usable). Buffers of 2 MiB and more are
// backed by transparent huge pages where the kernel offers them: every
// operation touches a random bucket, and with 4 KiB pages most of those
// accesses also miss the TLB.
void* allocate_buffer(size_t bytes) {
  constexpr size_t kHugePage = size_t{2} << 20;
  if (bytes < kHugePage) return std::aligned_alloc(64, (std::max<size_t>(bytes, 64) + 63) / 64 * 64);
  const size_t rounded = (bytes + kHugePage - 1) / kHugePage * kHugePage;
  void* p = std::aligned_alloc(kHugePage, rounded);
  if (p) madvise(p, rounded, MADV_HUGEPAGE);  // advice only: failure leaves 4 KiB pages
  return p;
}

template <class V, class Core>
Outcome run_upsert_at(Core& core, UpsertMode mode, uint64_t key, uint64_t hv, V value) {
  auto make = [value] { return value; };
  switch (mode) {
    case UpsertMode::kInsert: return core.template upsert<UpsertMode::kInsert>(key, hv, make);
    case UpsertMode::kInsertOrAssign: return core.template upsert<UpsertMode::kInsertOrAssign>(key, hv, make);
    case UpsertMode::kAssign: return core.template upsert<UpsertMode::kAssign>(key, hv, make);
  }
  return {Status::kInvalidKey};
}

template <class V, class Core>
Status run_upsert(Core& core, UpsertMode mode, uint64_t key, uint64_t hv, V value) {
  return run_upsert_at<V>(core, mode, key, hv, value).status;
}

// Single-key insertions look at the rebuild policy once every this many
// insertions outside the home bucket (per thread): in a table crowded by
// erased slots nearly every insertion is, in a healthy one few are.
constexpr uint32_t kDisplacedPerCheck = 64;

template <class V, class Core>
class CpuTable final : public TableImpl<V> {
  using Geo = Geometry<Core>;

 public:
  explicit CpuTable(const TableOptions& options)
      : options_(options), pool_(ThreadPool::shared()), rng_(options.seed) {
    storage_ = make_storage(Geo::buckets_for(options.capacity));
  }

  const TableOptions& options() const override { return options_; }
  size_t size() const override {
    const int64_t s = gate_.size_sum() + static_cast<int64_t>(view_counter(kSizeCounter).load());
    return s > 0 ? static_cast<size_t>(s) : 0;
  }
  size_t capacity() const override {
    SharedGuard guard(gate_);
    return slots_now();
  }
  size_t memory_bytes() const override {
    SharedGuard guard(gate_);
    size_t bytes = 0;
    for (const BufferSpec& b : Geo::buffers(storage_.buckets)) bytes += b.bytes;
    return bytes;
  }
  uint64_t bucket_of(uint64_t key) const override {
    SharedGuard guard(gate_);
    return storage_.core.home(hash_key(key));
  }

  void upsert(UpsertMode mode, const uint64_t* keys, const V* values, size_t n, Status* status) override {
    auto op = [&](Core& core, size_t i, uint64_t key, uint64_t hv) {
      return run_upsert<V>(core, mode, key, hv, values ? values[i] : V{});
    };
    reclaim_if_crowded();
    std::vector<size_t> full;
    uint64_t gen = bulk(n, nullptr, keys, status, true, op, &full);
    while (!full.empty()) {
      if (!grow(gen, full.size())) break;
      std::vector<size_t> again;
      gen = bulk(full.size(), full.data(), keys, status, true, op, &again);
      full.swap(again);
    }
  }

  void erase(const uint64_t* keys, size_t n, Status* status) override {
    bulk(n, nullptr, keys, status, true, [](Core& core, size_t, uint64_t key, uint64_t hv) {
      return core.erase(key, hv).status;
    }, nullptr);
  }

  void find(const uint64_t* keys, size_t n, Status* status, V* values) const override {
    auto* self = const_cast<CpuTable*>(this);
    self->bulk(n, nullptr, keys, status, false, [&](Core& core, size_t i, uint64_t key, uint64_t hv) {
      V v{};
      const Status s = core.find(key, hv, &v);
      if (values) values[i] = v;
      return s;
    }, nullptr);
  }

  void apply(const OpKind* kinds, const uint64_t* keys, const V* values, size_t n, Status* status, V* found) override {
    auto op = [&](Core& core, size_t i, uint64_t key, uint64_t hv) {
      switch (kinds[i]) {
        case OpKind::kInsert: return run_upsert<V>(core, UpsertMode::kInsert, key, hv, values ? values[i] : V{});
        case OpKind::kInsertOrAssign:
          return run_upsert<V>(core, kHasValues<V> ? UpsertMode::kInsertOrAssign : UpsertMode::kInsert, key, hv,
                                     values ? values[i] : V{});
        case OpKind::kErase: return core.erase(key, hv).status;
        case OpKind::kFind: {
          V v{};
          const Status s = core.find(key, hv, &v);
          if (found) found[i] = v;
          return s;
        }
      }
      return Status::kInvalidKey;
    };
    reclaim_if_crowded();
    std::vector<size_t> full;
    uint64_t gen = bulk(n, nullptr, keys, status, true, op, &full);
    while (!full.empty()) {
      if (!grow(gen, full.size())) break;
      std::vector<size_t> again;
      gen = bulk(full.size(), full.data(), keys, status, true, op, &again);
      full.swap(again);
    }
  }

  size_t extract(size_t n, ExtractOrder order, uint64_t* keys, V* values) override {
    if (n == 0) return 0;
    SharedGuard guard(gate_);
    Core core = storage_.core;
    const uint64_t positions = core.slot_count();
    uint64_t start;
    if (order == ExtractOrder::kRandom) {
      std::lock_guard lock(rng_mutex_);
      start = rng_() % positions;
    } else {
      start = cursor_.load(std::memory_order_relaxed) % positions;
    }
    size_t got = 0;
    uint64_t scanned = 0;
    while (got < n && scanned < positions) {
      const size_t need = n - got;
      if (need < kSerialExtract) {
        while (got < n && scanned < positions) {
          uint64_t k;
          V v{};
          if (core.extract_slot((start + scanned) % positions, k, v)) {
            keys[got] = k;
            if (values) values[got] = v;
            ++got;
          }
          ++scanned;
        }
        break;
      }
      // Large batches: a window of positions expected to hold about 1.25x the
      // keys still needed, scanned in parallel; each key found takes a ticket
      // (an output index) before removing it, a lost race leaves a hole.
      const size_t live = std::max<size_t>(size(), 1);
      const uint64_t window = std::min<uint64_t>(
          positions - scanned, static_cast<uint64_t>(static_cast<double>(need) * positions / live * 1.25) + 4096);
      std::atomic<size_t> tickets{0};
      uint64_t* out_keys = keys + got;
      V* out_values = values ? values + got : nullptr;
      pool_.parallel_for(0, window, kGrain, [&](size_t b, size_t e) {
        for (size_t j = b; j < e; ++j) {
          if (tickets.load(std::memory_order_relaxed) >= need) return;
          const uint64_t pos = (start + scanned + j) % positions;
          uint64_t k;
          V v{};
          if (!peek(core, pos)) continue;
          const size_t t = tickets.fetch_add(1, std::memory_order_relaxed);
          if (t >= need) return;
          if (core.extract_slot(pos, k, v)) {
            out_keys[t] = k;
            if (out_values) out_values[t] = v;
          } else {
            out_keys[t] = kEmptyKey;
          }
        }
      });
      const size_t used = std::min(tickets.load(), need);
      size_t kept = 0;
      for (size_t t = 0; t < used; ++t) {
        if (out_keys[t] == kEmptyKey) continue;
        out_keys[kept] = out_keys[t];
        if (out_values) out_values[kept] = out_values[t];
        ++kept;
      }
      got += kept;
      scanned += window;
    }
    cursor_.store((start + scanned) % positions, std::memory_order_relaxed);
    guard.add_size(-static_cast<int64_t>(got));
    if (counts_erased(core)) guard.add_erased(static_cast<int64_t>(got));
    return got;
  }

  void for_each(const std::function<void(uint64_t, V)>& fn) const override {
    SharedGuard guard(gate_);
    const Core& core = storage_.core;
    for (uint64_t pos = 0; pos < core.slot_count(); ++pos) {
      uint64_t k;
      V v{};
      if (read_live(core, pos, k, v)) fn(k, v);
    }
  }

  void clear() override {
    ExclusiveGuard guard(gate_);
    fill(storage_);
    reset_counters(0);
    cursor_.store(0);
    generation_.fetch_add(1);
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
    ExclusiveGuard guard(gate_);
    return validate_core(storage_.core, size(), counts_erased(storage_.core) ? erased_now() : kUntracked);
  }

  Status upsert_one(UpsertMode mode, uint64_t key, V value) override {
    if (!is_valid_key(key)) return Status::kInvalidKey;
    const uint64_t hv = hash_key(key);
    for (;;) {
      uint64_t gen;
      Status s;
      bool displaced = false;
      {
        SharedGuard guard(gate_);
        // The lock word's miss overlaps the bucket's instead of following it.
        prefetch(storage_.core, key, true);
        gen = generation_.load(std::memory_order_relaxed);
        const Outcome o = run_upsert_at<V>(storage_.core, mode, key, hv, value);
        s = o.status;
        guard.add_size(size_delta(s));
        if constexpr (std::is_same_v<Core, BucketCore<V>>) {
          displaced = s == Status::kInserted && storage_.core.lock_free() &&
                      static_cast<uint64_t>(o.slot) / Core::kSlots != storage_.core.home(hv);
        }
      }
      if (displaced) {
        thread_local uint32_t displaced_inserts = 0;
        if (++displaced_inserts % kDisplacedPerCheck == 0) reclaim_if_crowded();
      }
      if (s != Status::kFull || !grow(gen, 1)) return s;
    }
  }
  Status erase_one(uint64_t key) override {
    if (!is_valid_key(key)) return Status::kInvalidKey;
    SharedGuard guard(gate_);
    const Status s = storage_.core.erase(key, hash_key(key)).status;
    guard.add_size(size_delta(s));
    if (s == Status::kErased && counts_erased(storage_.core)) guard.add_erased(1);
    return s;
  }
  Status find_one(uint64_t key, V* value) const override {
    if (!is_valid_key(key)) return Status::kInvalidKey;
    SharedGuard guard(gate_);
    return storage_.core.find(key, hash_key(key), value);
  }

  BucketCore<V> bucket_core() const override { return layout_view<BucketCore>(storage_.core); }
  PaperCore<V> paper_core() const override { return layout_view<PaperCore>(storage_.core); }
  uint64_t* view_counters() const override { return view_counters_; }

  void upsert_device(UpsertMode, const uint64_t*, const V*, size_t, Status*, CUstream_st*) override { no_device(); }
  void erase_device(const uint64_t*, size_t, Status*, CUstream_st*) override { no_device(); }
  void find_device(const uint64_t*, size_t, Status*, V*, CUstream_st*) const override { no_device(); }
  size_t extract_device(size_t, ExtractOrder, uint64_t*, V*, CUstream_st*) override { no_device(); }

 private:
  // Callers hold the gate.
  size_t slots_now() const { return Geo::slots(storage_.buckets); }

  // Lock-free bucket tables: removals leave erased slots that rebuilds reclaim.
  bool reclaims_erased() const {
    return options_.layout == Layout::kBuckets && options_.insertion == Insertion::kLockFree;
  }

  std::atomic_ref<uint64_t> view_counter(int i) const { return std::atomic_ref<uint64_t>(view_counters_[i]); }
  // Erased slots waiting for a rebuild (lock-free bucket tables; 0 otherwise).
  size_t erased_now() const {
    const int64_t e = gate_.erased_sum() + static_cast<int64_t>(view_counter(kErasedCounter).load());
    return e > 0 ? static_cast<size_t>(e) : 0;
  }
  // Exclusive gate held: the table now holds `size` keys and no erased slot.
  void reset_counters(int64_t size) {
    gate_.reset_size(size);
    gate_.reset_erased();
    view_counter(kSizeCounter).store(0);
    view_counter(kErasedCounter).store(0);
  }

  struct Storage {
    std::array<HostBuffer, kBuffers> buffers;
    uint64_t buckets = 0;
    Core core{};
  };

  [[noreturn]] static void no_device() {
    throw Error(ErrorCode::kFailedPrecondition, "device arrays need a table on the CUDA backend");
  }

  // Whether a slot holds a key right now (extraction looks before it takes a ticket).
  static bool peek(const Core& core, uint64_t pos) {
    if constexpr (std::is_same_v<Core, BucketCore<V>>) {
      return is_valid_key(atomics::load(core.keys + pos));
    } else {
      return (atomics::load(core.flags_of(pos)) & entry_flags::kOccupied) != 0;
    }
  }

  // A slot's key and value while other calls may run.
  static bool read_live(const Core& core, uint64_t pos, uint64_t& key, V& value) {
    if constexpr (std::is_same_v<Core, BucketCore<V>>) {
      key = atomics::load(core.keys + pos);
      if (!is_valid_key(key)) return false;
      if constexpr (kHasValues<V>) return core.find(key, hash_key(key), &value) == Status::kFound;
      return true;
    } else {
      return core.read_occupied(pos, key, &value);
    }
  }

  Storage make_storage(uint64_t buckets) {
    Storage s;
    s.buckets = buckets;
    const auto specs = Geo::buffers(buckets);
    BufferPointers ptrs{};
    for (int i = 0; i < kBuffers; ++i) {
      void* p = allocate_buffer(specs[i].bytes);
      if (!p) throw Error(ErrorCode::kResourceExhausted, "hash table: out of host memory");
      s.buffers[i].reset(p);
      ptrs[i] = p;
    }
    s.core = Geo::bind(ptrs, buckets, options_.insertion);
    fill(s);
    return s;
  }

  void fill(Storage& s) {
    const auto specs = Geo::buffers(s.buckets);
    for (int i = 0; i < kBuffers; ++i) {
      auto* p = static_cast<unsigned char*>(s.buffers[i].get());
      const size_t bytes = specs[i].bytes;
      const uint8_t value = specs[i].fill;
      pool_.parallel_for(0, bytes, size_t{1} << 20, [&](size_t b, size_t e) { std::memset(p + b, value, e - b); });
    }
  }

  // Runs op over keys[idx[j]] (or keys[j] without idx) with the gate held by
  // this thread; the pool's workers rely on that hold. Returns the generation
  // the call ran on; indices whose op returned kFull go to *full.
  template <class Op>
  uint64_t bulk(size_t count, const size_t* idx, const uint64_t* keys, Status* status, bool write, const Op& op,
                std::vector<size_t>* full) {
    SharedGuard guard(gate_);
    const uint64_t gen = generation_.load(std::memory_order_relaxed);
    Core core = storage_.core;
    const bool erased_counted = counts_erased(core);
    std::mutex full_mutex;
    pool_.parallel_for(0, count, kGrain, [&](size_t b, size_t e) {
      int64_t delta = 0, erased = 0;
      std::vector<size_t> local_full;
      auto index = [&](size_t j) { return idx ? idx[j] : j; };
      for (size_t j = b; j < std::min(e, b + kAhead); ++j) prefetch(core, keys[index(j)], write);
      for (size_t j = b; j < e; ++j) {
        if (j + kAhead < e) prefetch(core, keys[index(j + kAhead)], write);
        const size_t i = index(j);
        const uint64_t key = keys[i];
        const Status s = is_valid_key(key) ? op(core, i, key, hash_key(key)) : Status::kInvalidKey;
        status[i] = s;
        delta += size_delta(s);
        erased += erased_counted && s == Status::kErased;
        if (s == Status::kFull && full) local_full.push_back(i);
      }
      gate_.add_size(Gate::my_stripe(), delta);
      gate_.add_erased(Gate::my_stripe(), erased);
      if (!local_full.empty()) {
        std::lock_guard lock(full_mutex);
        full->insert(full->end(), local_full.begin(), local_full.end());
      }
    });
    return gen;
  }

  static void prefetch(const Core& core, uint64_t key, bool write) {
    const uint64_t hv = hash_key(key);
    if (!write) {
      __builtin_prefetch(Geo::home_address(core, hv), 0);
      return;
    }
    // With write intent: an insertion or removal swaps a slot of the home
    // bucket (kLocked: also takes the lock word).
    __builtin_prefetch(Geo::home_address(core, hv), 1);
    if (const void* lock = Geo::lock_address(core, hv)) __builtin_prefetch(lock, 1);
  }

  // After insertions got kFull: grows (or rebuilds at the same size) unless
  // another thread did since generation `observed`. With growth off only a
  // table with erased slots is rebuilt, at its size. False when nothing can
  // make room.
  bool grow(uint64_t observed, size_t pending) {
    // Counts are exact only under the exclusive gate (concurrent calls add
    // theirs when they finish a chunk); tables that never reclaim skip it.
    if (!options_.grow && !reclaims_erased()) return false;
    ExclusiveGuard guard(gate_);
    if (generation_.load() != observed) return true;
    if (!options_.grow) return erased_now() > 0 && rebuild(slots_now(), false);
    const size_t target = next_capacity(slots_now(), size(), pending, erased_now());
    if (Geo::slots(Geo::buckets_for(target)) > std::max(options_.max_capacity, slots_now())) return false;
    return rebuild(target, true);
  }

  // Host insertions: rebuild at the same size first when erased slots crowd a
  // lock-free table (growth.h).
  void reclaim_if_crowded() {
    uint64_t gen;
    {
      SharedGuard guard(gate_);
      if (!counts_erased(storage_.core) || !crowded_by_erased(slots_now(), size(), erased_now())) return;
      gen = generation_.load();
    }
    ExclusiveGuard guard(gate_);
    if (generation_.load() == gen) rebuild(slots_now(), options_.grow);
  }

  // Exclusive gate held: moves every key into a table of at least `slots`
  // slots, doubling until all fit (when `may_double`). False (nothing changed)
  // past max_capacity or when the keys do not fit and may not double.
  bool rebuild(size_t slots, bool may_double) {
    const Core old = storage_.core;
    for (uint64_t buckets = Geo::buckets_for(slots);; buckets *= 2) {
      if (buckets != Geo::buckets_for(slots) && !may_double) return false;
      if (Geo::slots(buckets) > std::max(options_.max_capacity, slots_now())) return false;
      Storage fresh = make_storage(buckets);
      std::atomic<bool> failed{false};
      std::atomic<int64_t> moved{0};
      pool_.parallel_for(0, old.slot_count(), kGrain * 4, [&](size_t b, size_t e) {
        int64_t local = 0;
        for (size_t pos = b; pos < e && !failed.load(std::memory_order_relaxed); ++pos) {
          uint64_t k;
          V v{};
          if (!Geo::read_quiescent(old, pos, k, v)) continue;
          if (!fresh.core.insert_unique(k, hash_key(k), v)) {
            failed.store(true);
            return;
          }
          ++local;
        }
        moved.fetch_add(local);
      });
      if (failed.load()) continue;
      storage_ = std::move(fresh);
      reset_counters(moved.load());
      generation_.fetch_add(1);
      return true;
    }
  }

  TableOptions options_;
  ThreadPool& pool_;
  mutable Gate gate_;
  Storage storage_;
  alignas(64) mutable uint64_t view_counters_[kCounters] = {};  // changed by view operations (atomically)
  std::atomic<uint64_t> generation_{0};
  std::atomic<uint64_t> cursor_{0};
  std::mutex rng_mutex_;
  std::mt19937_64 rng_;
};

}  // namespace

template <class V>
std::unique_ptr<TableImpl<V>> make_cpu_table(const TableOptions& options) {
  if (options.layout == Layout::kPaper) return std::make_unique<CpuTable<V, PaperCore<V>>>(options);
  return std::make_unique<CpuTable<V, BucketCore<V>>>(options);
}

template std::unique_ptr<TableImpl<NoValue>> make_cpu_table(const TableOptions&);
template std::unique_ptr<TableImpl<uint32_t>> make_cpu_table(const TableOptions&);
template std::unique_ptr<TableImpl<uint64_t>> make_cpu_table(const TableOptions&);

}  // namespace slamcast::hashing::detail
