// CPU benchmarks of the hash set against tbb::concurrent_hash_map and
// libcuckoo in the same run: insert, find hit, find miss, erase, extract and a
// 50/25/25 insert/find/erase mix, 1 and 2 threads, uniform random keys and
// voxel-like keys (a camera walk: about 97% of the keys repeat).
//
//   hashing_cpu_bench --benchmark_filter=mixed --benchmark_min_time=0.3
//   SLAMCAST_BENCH_LOG2=24 hashing_cpu_bench ...   (2^24 keys instead of 2^20)
//
// slamcast tables are driven through their single-key calls (insert_one, ...)
// like the others; the "slamcast-bulk" rows use the bulk calls, the
// "slamcast-locked" rows the default layout with locked insertion (the
// previous default), "slamcast-paper" the paper's layout.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cstdlib>
#include <functional>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <unordered_set>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/hash.h"
#include "slamcast/hashing/hash_set.h"

#if SLAMCAST_HAVE_TBB
#include <tbb/concurrent_hash_map.h>
#endif
#if SLAMCAST_HAVE_LIBCUCKOO
#include <libcuckoo/cuckoohash_map.hh>
#endif

namespace {

using slamcast::hashing::ExtractOrder;
using slamcast::hashing::HashSet;
using slamcast::hashing::Insertion;
using slamcast::hashing::Layout;
using slamcast::hashing::Status;
using slamcast::hashing::TableOptions;

// --- key sets ---------------------------------------------------------------

struct Workload {
  std::vector<uint64_t> keys;    // inserted (with repeats for voxel keys)
  std::vector<uint64_t> misses;  // never inserted
  std::vector<uint64_t> range;   // key range of the mixed load (twice the distinct keys)
  size_t distinct = 0;
};

std::vector<uint64_t> uniform_keys(size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<uint64_t> keys(n);
  for (auto& k : keys) k = rng() >> 1;
  return keys;
}

// A walk of the camera through space; each step (a frame) touches the blocks
// around it 2048 times: about 3% of the keys are distinct.
std::vector<uint64_t> voxel_walk(size_t n, uint64_t seed, int offset) {
  std::mt19937_64 rng(seed);
  std::vector<uint64_t> keys;
  keys.reserve(n);
  int x = offset, y = 0, z = 0;
  while (keys.size() < n) {
    x += static_cast<int>(rng() % 3) - 1;
    y += static_cast<int>(rng() % 3) - 1;
    z += static_cast<int>(rng() % 3) - 1;
    for (int i = 0; i < 2048 && keys.size() < n; ++i) {
      keys.push_back(slamcast::BlockKey(x + static_cast<int>(rng() % 13) - 6, y + static_cast<int>(rng() % 13) - 6,
                                        z + static_cast<int>(rng() % 7) - 3)
                         .packed());
    }
  }
  return keys;
}

const Workload& workload(bool voxel, size_t n) {
  static std::map<std::pair<bool, size_t>, Workload> cache;
  auto it = cache.find({voxel, n});
  if (it != cache.end()) return it->second;
  Workload w;
  if (!voxel) {
    w.keys = uniform_keys(n, 1);
    w.misses = uniform_keys(n, 2);
    w.distinct = n;
    w.range = w.keys;
    const std::vector<uint64_t> more = uniform_keys(n, 3);
    w.range.insert(w.range.end(), more.begin(), more.end());
  } else {
    w.keys = voxel_walk(n, 4, 0);
    w.misses = voxel_walk(n, 5, 1 << 19);
    std::unordered_set<uint64_t> d(w.keys.begin(), w.keys.end());
    w.distinct = d.size();
    w.range.assign(d.begin(), d.end());
    const std::vector<uint64_t> other = voxel_walk(n, 6, 1 << 18);
    std::unordered_set<uint64_t> o(other.begin(), other.end());
    for (uint64_t k : o) {
      if (w.range.size() >= 2 * w.distinct) break;
      if (!d.count(k)) w.range.push_back(k);
    }
  }
  return cache.emplace(std::make_pair(voxel, n), std::move(w)).first->second;
}

// --- tables under test --------------------------------------------------------

struct Table {
  virtual ~Table() = default;
  virtual bool insert(uint64_t k) = 0;
  virtual bool find(uint64_t k) = 0;
  virtual bool erase(uint64_t k) = 0;
  // Whole arrays at once (default: one by one).
  virtual void insert_all(const uint64_t* k, size_t n) {
    for (size_t i = 0; i < n; ++i) insert(k[i]);
  }
  virtual size_t find_all(const uint64_t* k, size_t n) {
    size_t hits = 0;
    for (size_t i = 0; i < n; ++i) hits += find(k[i]);
    return hits;
  }
  virtual void erase_all(const uint64_t* k, size_t n) {
    for (size_t i = 0; i < n; ++i) erase(k[i]);
  }
  virtual bool has_extract() const { return false; }
  virtual size_t extract(size_t) { return 0; }
};

class Slamcast : public Table {
 public:
  Slamcast(Layout layout, Insertion insertion, size_t capacity, bool bulk) : bulk_(bulk) {
    TableOptions o;
    o.layout = layout;
    o.insertion = insertion;
    o.capacity = capacity;
    set_ = std::make_unique<HashSet<uint64_t>>(o);
  }
  bool insert(uint64_t k) override { return set_->insert_one(k) == Status::kInserted; }
  bool find(uint64_t k) override { return set_->contains_one(k); }
  bool erase(uint64_t k) override { return set_->erase_one(k) == Status::kErased; }
  void insert_all(const uint64_t* k, size_t n) override {
    if (!bulk_) return Table::insert_all(k, n);
    status_.resize(n);
    set_->insert(std::span<const uint64_t>(k, n), status_);
  }
  size_t find_all(const uint64_t* k, size_t n) override {
    if (!bulk_) return Table::find_all(k, n);
    status_.resize(n);
    set_->find(std::span<const uint64_t>(k, n), status_);
    return static_cast<size_t>(std::count(status_.begin(), status_.end(), Status::kFound));
  }
  void erase_all(const uint64_t* k, size_t n) override {
    if (!bulk_) return Table::erase_all(k, n);
    status_.resize(n);
    set_->erase(std::span<const uint64_t>(k, n), status_);
  }
  bool has_extract() const override { return true; }
  size_t extract(size_t n) override { return set_->extract(n).size(); }

 private:
  std::unique_ptr<HashSet<uint64_t>> set_;
  bool bulk_;
  std::vector<Status> status_;
};

// All tables hash with the same mixer: the standard library's identity hash of
// integers makes packed block coordinates collide in TBB's table.
struct Mix {
  size_t operator()(uint64_t k) const { return slamcast::MixHash{}(k); }
  // tbb::concurrent_hash_map's HashCompare.
  static size_t hash(uint64_t k) { return slamcast::MixHash{}(k); }
  static bool equal(uint64_t a, uint64_t b) { return a == b; }
};

#if SLAMCAST_HAVE_TBB
class Tbb : public Table {
 public:
  explicit Tbb(size_t capacity) : map_(capacity) {}
  bool insert(uint64_t k) override { return map_.insert({k, 0}); }
  bool find(uint64_t k) override {
    Map::const_accessor a;
    return map_.find(a, k);
  }
  bool erase(uint64_t k) override { return map_.erase(k); }

 private:
  using Map = tbb::concurrent_hash_map<uint64_t, uint8_t, Mix>;
  Map map_;
};
#endif

#if SLAMCAST_HAVE_LIBCUCKOO
class Cuckoo : public Table {
 public:
  explicit Cuckoo(size_t capacity) : map_(capacity) {}
  bool insert(uint64_t k) override { return map_.insert(k, 0); }
  bool find(uint64_t k) override { return map_.contains(k); }
  bool erase(uint64_t k) override { return map_.erase(k); }

 private:
  libcuckoo::cuckoohash_map<uint64_t, uint8_t, Mix> map_;
};
#endif

using Factory = std::function<std::unique_ptr<Table>(size_t capacity)>;

std::vector<std::pair<std::string, Factory>> tables() {
  std::vector<std::pair<std::string, Factory>> t = {
      {"slamcast", [](size_t c) { return std::make_unique<Slamcast>(Layout::kBuckets, Insertion::kLockFree, c, false); }},
      {"slamcast-bulk", [](size_t c) { return std::make_unique<Slamcast>(Layout::kBuckets, Insertion::kLockFree, c, true); }},
      {"slamcast-locked",
       [](size_t c) { return std::make_unique<Slamcast>(Layout::kBuckets, Insertion::kLocked, c, false); }},
      {"slamcast-paper", [](size_t c) { return std::make_unique<Slamcast>(Layout::kPaper, Insertion::kLocked, c, false); }},
  };
#if SLAMCAST_HAVE_TBB
  t.emplace_back("tbb", [](size_t c) { return std::make_unique<Tbb>(c); });
#endif
#if SLAMCAST_HAVE_LIBCUCKOO
  t.emplace_back("libcuckoo", [](size_t c) { return std::make_unique<Cuckoo>(c); });
#endif
  return t;
}

// --- drivers --------------------------------------------------------------------

// Runs fn(t) on `threads` threads (the calling one included) and waits.
void on_threads(int threads, const std::function<void(int)>& fn) {
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(fn, t);
  fn(0);
  for (auto& th : pool) th.join();
}

template <class F>
void split(const std::vector<uint64_t>& v, int threads, int t, F&& f) {
  const size_t b = v.size() * t / threads, e = v.size() * (t + 1) / threads;
  f(v.data() + b, e - b);
}

enum class Op { kInsert, kFindHit, kFindMiss, kErase, kExtract, kMixed };
const char* op_name(Op op) {
  switch (op) {
    case Op::kInsert: return "insert";
    case Op::kFindHit: return "find_hit";
    case Op::kFindMiss: return "find_miss";
    case Op::kErase: return "erase";
    case Op::kExtract: return "extract";
    case Op::kMixed: return "mixed_50_25_25";
  }
  return "";
}

void run(benchmark::State& state, const Factory& make, Op op, bool voxel, size_t n, double load, int threads) {
  const Workload& w = workload(voxel, n);
  // Capacity in slots for the distinct keys at this load factor.
  const size_t capacity = static_cast<size_t>(static_cast<double>(w.distinct) / load);
  std::unique_ptr<Table> table;
  auto preload = [&] {
    table = make(capacity);
    table->insert_all(w.keys.data(), w.keys.size());
  };
  // Mixed load: per thread a fixed random sequence over the key range.
  std::vector<std::vector<std::pair<uint8_t, uint64_t>>> mixed(threads);
  if (op == Op::kMixed) {
    for (int t = 0; t < threads; ++t) {
      std::mt19937_64 rng(100 + t);
      mixed[t].resize(w.keys.size() / threads);
      for (auto& m : mixed[t]) {
        const unsigned r = rng() % 4;
        m = {static_cast<uint8_t>(r < 2 ? 0 : r == 2 ? 1 : 2), w.range[rng() % w.range.size()]};
      }
    }
  }
  if (op == Op::kFindHit || op == Op::kFindMiss) preload();
  size_t items = 0;
  for (auto _ : state) {
    if (op != Op::kFindHit && op != Op::kFindMiss) {
      state.PauseTiming();
      if (op == Op::kInsert) {
        table = make(capacity);
      } else {
        preload();
      }
      state.ResumeTiming();
    }
    switch (op) {
      case Op::kInsert:
        on_threads(threads, [&](int t) { split(w.keys, threads, t, [&](const uint64_t* k, size_t m) { table->insert_all(k, m); }); });
        items += w.keys.size();
        break;
      case Op::kFindHit:
      case Op::kFindMiss: {
        const auto& keys = op == Op::kFindHit ? w.keys : w.misses;
        on_threads(threads, [&](int t) {
          split(keys, threads, t, [&](const uint64_t* k, size_t m) { benchmark::DoNotOptimize(table->find_all(k, m)); });
        });
        items += keys.size();
        break;
      }
      case Op::kErase:
        on_threads(threads, [&](int t) { split(w.keys, threads, t, [&](const uint64_t* k, size_t m) { table->erase_all(k, m); }); });
        items += w.keys.size();
        break;
      case Op::kExtract:
        on_threads(threads, [&](int) {
          while (table->extract(4096) == 4096) {
          }
        });
        items += w.distinct;
        break;
      case Op::kMixed:
        on_threads(threads, [&](int t) {
          for (const auto& [kind, k] : mixed[t]) {
            if (kind == 0) {
              benchmark::DoNotOptimize(table->insert(k));
            } else if (kind == 1) {
              benchmark::DoNotOptimize(table->find(k));
            } else {
              benchmark::DoNotOptimize(table->erase(k));
            }
          }
        });
        items += mixed[0].size() * threads;
        break;
    }
  }
  state.SetItemsProcessed(static_cast<int64_t>(items));
  state.counters["distinct_keys"] = static_cast<double>(w.distinct);
}

int register_all() {
  const char* log2_env = std::getenv("SLAMCAST_BENCH_LOG2");
  const int log2 = log2_env ? std::atoi(log2_env) : 20;
  const size_t n = size_t{1} << log2;
  for (Op op : {Op::kMixed, Op::kInsert, Op::kFindHit, Op::kFindMiss, Op::kErase, Op::kExtract}) {
    for (const auto& [name, make] : tables()) {
      if (op == Op::kExtract && name.rfind("slamcast", 0) != 0) continue;
      if (op == Op::kMixed && name == "slamcast-bulk") continue;  // single-key mix only
      for (bool voxel : {false, true}) {
        for (double load : {0.5, 0.8, 0.9}) {
          for (int threads : {1, 2}) {
            const std::string bench = std::string(op_name(op)) + "/" + name + "/" + (voxel ? "voxel" : "uniform") +
                                      "/n:2^" + std::to_string(log2) + "/lf:" + std::to_string(load).substr(0, 3) +
                                      "/threads:" + std::to_string(threads);
            benchmark::RegisterBenchmark(bench.c_str(), [=, make = make](benchmark::State& s) {
              run(s, make, op, voxel, n, load, threads);
            })->UseRealTime()->Unit(benchmark::kMillisecond);
          }
        }
      }
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  register_all();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
