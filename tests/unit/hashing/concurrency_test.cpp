// Concurrent use: mixed randomized rounds reconciled against std containers,
// and the races the paper's lineage gets wrong. Host threads drive the table
// with single-key calls (CPU backend) or bulk calls (every backend; on the GPU
// each bulk call is thousands of threads at once).

#include <gtest/gtest.h>

#include <atomic>
#include <map>
#include <mutex>
#include <random>
#include <thread>
#include <unordered_map>
#include <unordered_set>

#include "test_support.h"

namespace slamcast::hashing::testing {
namespace {

constexpr size_t kWorkers = 4;

uint32_t value_of(uint64_t key) { return static_cast<uint32_t>(key * 0x9E3779B1u) ^ 0x5bd1e995u; }

// Uniform driver over HashSet<uint64_t> and HashMap<uint64_t, uint32_t> (whose
// values are always value_of(key), so a value read for the wrong key shows).
template <class Table>
struct Driver;

template <>
struct Driver<HashSet<uint64_t>> {
  HashSet<uint64_t>& t;
  std::vector<Status> apply(const std::vector<std::pair<OpKind, uint64_t>>& ops) {
    std::vector<SetOp<uint64_t>> v(ops.size());
    for (size_t i = 0; i < ops.size(); ++i) v[i] = {ops[i].first, ops[i].second};
    return t.apply(v);
  }
  Status one(OpKind kind, uint64_t k) {
    switch (kind) {
      case OpKind::kInsert:
      case OpKind::kInsertOrAssign: return t.insert_one(k);
      case OpKind::kErase: return t.erase_one(k);
      case OpKind::kFind: return t.contains_one(k) ? Status::kFound : Status::kNotFound;
    }
    return Status::kInvalidKey;
  }
  std::vector<uint64_t> extract(size_t n) { return t.extract(n); }
  std::vector<uint64_t> keys() { return t.keys(); }
};

template <>
struct Driver<HashMap<uint64_t, uint32_t>> {
  HashMap<uint64_t, uint32_t>& t;
  std::vector<Status> apply(const std::vector<std::pair<OpKind, uint64_t>>& ops) {
    std::vector<MapOp<uint64_t, uint32_t>> v(ops.size());
    for (size_t i = 0; i < ops.size(); ++i) v[i] = {ops[i].first, ops[i].second, value_of(ops[i].second)};
    const FindResult<uint32_t> r = t.apply(v);
    for (size_t i = 0; i < ops.size(); ++i) {
      if (r.status[i] == Status::kFound) {
        EXPECT_EQ(r.values[i], value_of(ops[i].second));
      }
    }
    return r.status;
  }
  Status one(OpKind kind, uint64_t k) {
    switch (kind) {
      case OpKind::kInsert: return t.insert_one(k, value_of(k));
      case OpKind::kInsertOrAssign: return t.insert_or_assign_one(k, value_of(k));
      case OpKind::kErase: return t.erase_one(k);
      case OpKind::kFind: {
        const std::optional<uint32_t> v = t.find_one(k);
        if (v) {
          EXPECT_EQ(*v, value_of(k));
        }
        return v ? Status::kFound : Status::kNotFound;
      }
    }
    return Status::kInvalidKey;
  }
  std::vector<uint64_t> extract(size_t n) {
    std::vector<uint64_t> keys;
    for (const auto& [k, v] : t.extract(n)) {
      EXPECT_EQ(v, value_of(k));
      keys.push_back(k);
    }
    return keys;
  }
  std::vector<uint64_t> keys() {
    std::vector<uint64_t> keys;
    for (const auto& [k, v] : t.items()) {
      EXPECT_EQ(v, value_of(k));
      keys.push_back(k);
    }
    return keys;
  }
};

// Runs `ops` split over kWorkers threads (single-key calls when `single`, bulk
// calls otherwise) while one more thread extracts up to `extract_budget` keys.
// Returns the statuses and how often each key was extracted.
template <class Table>
std::pair<std::vector<Status>, std::unordered_map<uint64_t, int>> run_concurrently(
    Driver<Table>& d, const std::vector<std::pair<OpKind, uint64_t>>& ops, bool single, size_t bulk_size,
    size_t extract_batch, size_t extract_budget) {
  std::vector<Status> status(ops.size());
  std::atomic<size_t> running{kWorkers};
  std::vector<std::thread> threads;
  for (size_t w = 0; w < kWorkers; ++w) {
    threads.emplace_back([&, w] {
      const size_t b = ops.size() * w / kWorkers, e = ops.size() * (w + 1) / kWorkers;
      if (single) {
        for (size_t i = b; i < e; ++i) status[i] = d.one(ops[i].first, ops[i].second);
      } else {
        for (size_t i = b; i < e; i += bulk_size) {
          const size_t n = std::min(bulk_size, e - i);
          const std::vector<std::pair<OpKind, uint64_t>> part(ops.begin() + i, ops.begin() + i + n);
          const std::vector<Status> s = d.apply(part);
          std::copy(s.begin(), s.end(), status.begin() + i);
        }
      }
      running.fetch_sub(1);
    });
  }
  std::unordered_map<uint64_t, int> extracted;
  size_t taken = 0;
  while (running.load() > 0 && taken < extract_budget) {
    for (uint64_t k : d.extract(extract_batch)) {
      ++extracted[k];
      ++taken;
    }
  }
  for (auto& t : threads) t.join();
  return {status, extracted};
}

// Whether one key's status and extraction count are possible in some
// interleaving, and whether the key is stored afterwards.
::testing::AssertionResult reconcile(OpKind kind, bool pre, Status st, int x, bool& present) {
  auto bad = [&] {
    return ::testing::AssertionFailure() << "op " << static_cast<int>(kind) << " pre " << pre << " status "
                                         << to_string(st) << " extracted " << x;
  };
  switch (kind) {
    case OpKind::kFind:
      if (pre && st == Status::kFound && x <= 1) return present = x == 0, ::testing::AssertionSuccess();
      if (pre && st == Status::kNotFound && x == 1) return present = false, ::testing::AssertionSuccess();
      if (!pre && st == Status::kNotFound && x == 0) return present = false, ::testing::AssertionSuccess();
      return bad();
    case OpKind::kInsert:
    case OpKind::kInsertOrAssign: {
      const Status kept = kind == OpKind::kInsert ? Status::kPresent : Status::kAssigned;
      if (pre && st == kept && x <= 1) return present = x == 0, ::testing::AssertionSuccess();
      if (pre && st == Status::kInserted && (x == 1 || x == 2)) return present = x == 1, ::testing::AssertionSuccess();
      if (!pre && st == Status::kInserted && x <= 1) return present = x == 0, ::testing::AssertionSuccess();
      return bad();
    }
    case OpKind::kErase:
      if (pre && st == Status::kErased && x == 0) return present = false, ::testing::AssertionSuccess();
      if (pre && st == Status::kNotFound && x == 1) return present = false, ::testing::AssertionSuccess();
      if (!pre && st == Status::kNotFound && x == 0) return present = false, ::testing::AssertionSuccess();
      return bad();
  }
  return bad();
}

class ConcurrencyTest : public ::testing::TestWithParam<Param> {
 protected:
  template <class Table>
  void mixed_rounds(size_t rounds, size_t batch) {
    const Param p = GetParam();
    Table table(options_for(p, 1024));
    Driver<Table> d{table};
    std::mt19937_64 rng(p.layout == Layout::kBuckets ? 1 : 2);
    // The oracle is indexed by position in the key range (flat arrays: the
    // reconciliation must not cost more than the table under test).
    const size_t range = 2 * batch;
    std::vector<uint64_t> pool(range);
    std::unordered_map<uint64_t, uint32_t> index_of;
    index_of.reserve(range);
    for (size_t i = 0; i < range; ++i) {
      pool[i] = (i + 1) * 0x9E3779B97F4A7C15ull >> 1;
      index_of.emplace(pool[i], static_cast<uint32_t>(i));
    }
    std::vector<char> oracle(range, 0), next(range, 0), touched(range, 0);
    std::vector<int> times_extracted(range, 0);
    size_t oracle_size = 0;
    std::vector<uint32_t> order(range);
    for (uint32_t i = 0; i < range; ++i) order[i] = i;
    for (size_t round = 0; round < rounds; ++round) {
      // Distinct keys within a round; insert 40%, erase 30%, find 30%.
      std::shuffle(order.begin(), order.end(), rng);
      std::vector<std::pair<OpKind, uint64_t>> ops(batch);
      for (size_t i = 0; i < batch; ++i) {
        const unsigned r = rng() % 10;
        OpKind kind = r < 4 ? OpKind::kInsert : r < 7 ? OpKind::kErase : OpKind::kFind;
        if (kind == OpKind::kInsert && std::is_same_v<Table, HashMap<uint64_t, uint32_t>> && (rng() & 1)) {
          kind = OpKind::kInsertOrAssign;
        }
        ops[i] = {kind, pool[order[i]]};
      }
      const bool single = !on_gpu(p) && round % 2 == 0;
      auto [status, extracted] =
          run_concurrently(d, ops, single, on_gpu(p) ? batch / 8 : 256, on_gpu(p) ? 4096 : 32, batch / 10);
      std::fill(times_extracted.begin(), times_extracted.end(), 0);
      for (const auto& [k, x] : extracted) {
        const auto it = index_of.find(k);
        ASSERT_NE(it, index_of.end()) << "extracted a key never stored: " << k;
        times_extracted[it->second] = x;
      }
      std::fill(touched.begin(), touched.end(), 0);
      std::fill(next.begin(), next.end(), 0);
      for (size_t i = 0; i < batch; ++i) {
        const uint32_t j = order[i];
        touched[j] = 1;
        bool present = false;
        ASSERT_TRUE(reconcile(ops[i].first, oracle[j] != 0, status[i], times_extracted[j], present))
            << "round " << round << " key " << pool[j];
        next[j] = present;
      }
      for (size_t j = 0; j < range; ++j) {
        if (touched[j]) continue;
        if (!oracle[j]) {
          ASSERT_EQ(times_extracted[j], 0) << "extracted a key not stored: " << pool[j];
          continue;
        }
        ASSERT_LE(times_extracted[j], 1) << "key " << pool[j] << " extracted twice";
        next[j] = times_extracted[j] == 0;
      }
      oracle.swap(next);
      oracle_size = static_cast<size_t>(std::count(oracle.begin(), oracle.end(), 1));
      ASSERT_EQ(table.size(), oracle_size) << "round " << round;
      const std::vector<uint64_t> keys = d.keys();
      ASSERT_EQ(keys.size(), oracle_size);
      for (uint64_t k : keys) {
        const auto it = index_of.find(k);
        ASSERT_TRUE(it != index_of.end() && oracle[it->second]) << "round " << round << " stray key " << k;
      }
      const ValidationReport report = table.validate();
      ASSERT_TRUE(report.ok) << "round " << round << ": " << report.message;
    }
  }
};

// At normal scale 3 x 10^6 set and 2 x 10^6 map operations per layout and
// insertion mode (1.5 x 10^7 in all).
TEST_P(ConcurrencyTest, MixedSetRoundsReconcile) {
  mixed_rounds<HashSet<uint64_t>>(scaled(30, 8), scaled(100000, 8000));
}

TEST_P(ConcurrencyTest, MixedMapRoundsReconcile) {
  mixed_rounds<HashMap<uint64_t, uint32_t>>(scaled(20, 6), scaled(100000, 8000));
}

// Many threads insert and erase the same few keys: successful inserts and
// erases of a key must alternate, so their counts differ by the change in presence.
TEST_P(ConcurrencyTest, SameFewKeysKeepCount) {
  const Param p = GetParam();
  HashSet<uint64_t> set(options_for(p, 256));
  Driver<HashSet<uint64_t>> d{set};
  const std::vector<uint64_t> keys = {11, 12, 13, 14, 15, 16, 17, 18};
  const size_t rounds = scaled(10, 3), per_round = scaled(400000, 20000);
  std::mt19937_64 rng(5);
  for (size_t round = 0; round < rounds; ++round) {
    std::map<uint64_t, bool> before;
    for (uint64_t k : keys) before[k] = set.contains_one(k);
    std::vector<std::pair<OpKind, uint64_t>> ops(per_round);
    for (auto& op : ops) {
      const unsigned r = rng() % 10;
      op = {r < 5 ? OpKind::kInsert : r < 9 ? OpKind::kErase : OpKind::kFind, keys[rng() % keys.size()]};
    }
    auto [status, extracted] = run_concurrently(d, ops, !on_gpu(p) && round % 2 == 0, on_gpu(p) ? 50000 : 64,
                                                4, per_round / 100);
    std::map<uint64_t, long> net;
    for (size_t i = 0; i < ops.size(); ++i) {
      if (status[i] == Status::kInserted) ++net[ops[i].second];
      if (status[i] == Status::kErased) --net[ops[i].second];
    }
    for (const auto& [k, x] : extracted) net[k] -= x;
    for (uint64_t k : keys) {
      const long after = set.contains_one(k);
      ASSERT_EQ(net[k], after - static_cast<long>(before[k])) << "round " << round << " key " << k;
    }
    const ValidationReport report = set.validate();
    ASSERT_TRUE(report.ok) << report.message;
  }
}

// Keys sharing one home bucket: heads are erased and re-inserted (leaving holes
// in front of the chain) while other threads append to the chain and re-insert
// keys stored behind the holes, which must always be found present.
TEST_P(ConcurrencyTest, EraseHeadWhileChainGrows) {
  const Param p = GetParam();
  const TableOptions options = options_for(p, 4096, /*grow=*/false);
  HashSet<uint64_t> set(options);
  Driver<HashSet<uint64_t>> d{set};
  const std::vector<uint64_t> keys = colliding_keys(options, 40, 77);
  const std::vector<uint64_t> heads(keys.begin(), keys.begin() + 4), tails(keys.begin() + 4, keys.begin() + 8),
      chain(keys.begin() + 8, keys.end());
  const size_t rounds = scaled(20, 4), per_round = scaled(100000, 8000);
  std::mt19937_64 rng(6);
  for (size_t round = 0; round < rounds; ++round) {
    set.clear();
    set.insert(heads);
    set.insert(tails);
    std::vector<std::pair<OpKind, uint64_t>> ops(per_round);
    for (auto& op : ops) {
      const unsigned r = rng() % 6;
      if (r < 2) {
        op = {r == 0 ? OpKind::kErase : OpKind::kInsert, heads[rng() % heads.size()]};
      } else if (r < 4) {
        op = {r == 2 ? OpKind::kInsert : OpKind::kFind, tails[rng() % tails.size()]};
      } else {
        op = {r == 4 ? OpKind::kInsert : OpKind::kErase, chain[rng() % chain.size()]};
      }
    }
    auto [status, extracted] =
        run_concurrently(d, ops, !on_gpu(p) && round % 2 == 0, on_gpu(p) ? 20000 : 64, 1, 0);
    std::map<uint64_t, long> net;
    for (size_t i = 0; i < ops.size(); ++i) {
      const uint64_t k = ops[i].second;
      if (std::find(tails.begin(), tails.end(), k) != tails.end()) {
        ASSERT_TRUE(status[i] == Status::kPresent || status[i] == Status::kFound)
            << "round " << round << ": a key stored behind erased heads got " << to_string(status[i]);
      }
      if (status[i] == Status::kInserted) ++net[k];
      if (status[i] == Status::kErased) --net[k];
    }
    for (uint64_t k : heads) ASSERT_EQ(net[k], static_cast<long>(set.contains_one(k)) - 1) << k;
    for (uint64_t k : chain) ASSERT_EQ(net[k], static_cast<long>(set.contains_one(k))) << k;
    for (uint64_t k : tails) ASSERT_TRUE(set.contains_one(k));
    const ValidationReport report = set.validate();
    ASSERT_TRUE(report.ok) << "round " << round << ": " << report.message;
  }
}

// Lock-free insertion's own race: many threads insert the same keys at once
// (on the GPU, thousands of copies of a key in one kernel) while others erase
// them, with keys of one home bucket only, so that erased slots pile up in
// front and the keys are displaced (control-word registration and release
// race too), growth off (a lock-free table rebuilds at its size when the probe
// sequence runs out of empty slots). Resident keys, stored behind the churn,
// must be found at every moment; successful inserts and erases of a key
// alternate; validate() checks uniqueness and the exact control words.
TEST_P(ConcurrencyTest, DuplicateInsertsBehindErasedSlots) {
  const Param p = GetParam();
  const TableOptions options = options_for(p, 4096, /*grow=*/false);
  HashSet<uint64_t> set(options);
  Driver<HashSet<uint64_t>> d{set};
  const std::vector<uint64_t> keys = colliding_keys(options, 30, 91);
  const std::vector<uint64_t> fill(keys.begin(), keys.begin() + 6), resident(keys.begin() + 6, keys.begin() + 10),
      churn(keys.begin() + 10, keys.end());
  const size_t rounds = scaled(12, 3), per_round = scaled(100000, 8000);
  std::mt19937_64 rng(93);
  for (size_t round = 0; round < rounds; ++round) {
    set.clear();
    // The home bucket and the next one on the probe sequence hold erased slots
    // (kLockFree) or reusable ones (kLocked) in front of the resident keys.
    set.insert(fill);
    set.insert(resident);
    set.erase(fill);
    std::map<uint64_t, bool> before;
    for (uint64_t k : churn) before[k] = set.contains_one(k);
    std::vector<std::pair<OpKind, uint64_t>> ops(per_round);
    for (auto& op : ops) {
      const unsigned r = rng() % 10;
      if (r < 1) {
        op = {r == 0 ? OpKind::kFind : OpKind::kInsert, resident[rng() % resident.size()]};
      } else {
        const std::vector<uint64_t>& pool = r < 3 ? fill : churn;
        op = {r < 7 ? OpKind::kInsert : r < 9 ? OpKind::kErase : OpKind::kFind, pool[rng() % pool.size()]};
      }
    }
    auto [status, extracted] =
        run_concurrently(d, ops, !on_gpu(p) && round % 2 == 0, on_gpu(p) ? 25000 : 64, 1, 0);
    std::map<uint64_t, long> net;
    for (size_t i = 0; i < ops.size(); ++i) {
      const uint64_t k = ops[i].second;
      ASSERT_NE(status[i], Status::kFull) << "round " << round << ": 30 keys must fit their probe sequence";
      if (std::find(resident.begin(), resident.end(), k) != resident.end()) {
        ASSERT_TRUE(status[i] == Status::kPresent || status[i] == Status::kFound)
            << "round " << round << ": a resident key got " << to_string(status[i]);
      }
      if (status[i] == Status::kInserted) ++net[k];
      if (status[i] == Status::kErased) --net[k];
    }
    for (uint64_t k : fill) ASSERT_EQ(net[k], static_cast<long>(set.contains_one(k))) << "round " << round << " " << k;
    for (uint64_t k : churn) {
      ASSERT_EQ(net[k], static_cast<long>(set.contains_one(k)) - static_cast<long>(before[k]))
          << "round " << round << " " << k;
    }
    for (uint64_t k : resident) ASSERT_TRUE(set.contains_one(k));
    EXPECT_EQ(set.capacity(), HashSet<uint64_t>(options).capacity()) << "growth is off";
    const ValidationReport report = set.validate();
    ASSERT_TRUE(report.ok) << "round " << round << ": " << report.message;
  }
}

// Inserters and extractors at once: every inserted key comes out exactly once.
TEST_P(ConcurrencyTest, ExtractRacingInsertTakesEachKeyOnce) {
  const Param p = GetParam();
  HashSet<uint64_t> set(options_for(p, 1024));
  const size_t n = scaled(400000, 20000);
  const std::vector<uint64_t> keys = distinct_keys(n, 31);
  std::atomic<size_t> inserting{2};
  std::vector<std::thread> inserters;
  std::atomic<size_t> not_inserted{0};
  for (size_t w = 0; w < 2; ++w) {
    inserters.emplace_back([&, w] {
      const size_t b = n * w / 2, e = n * (w + 1) / 2;
      const size_t step = on_gpu(p) ? 20000 : 500;
      for (size_t i = b; i < e; i += step) {
        const std::span<const uint64_t> part(keys.data() + i, std::min(step, e - i));
        if (!on_gpu(p) && (i / step) % 2 == 0) {
          for (uint64_t k : part) not_inserted += set.insert_one(k) != Status::kInserted;
        } else {
          for (Status s : set.insert(part)) not_inserted += s != Status::kInserted;
        }
      }
      inserting.fetch_sub(1);
    });
  }
  std::vector<std::vector<uint64_t>> got(2);
  std::vector<std::thread> extractors;
  for (size_t x = 0; x < 2; ++x) {
    extractors.emplace_back([&, x] {
      while (inserting.load() > 0) {
        const std::vector<uint64_t> part =
            set.extract(on_gpu(p) ? 8192 : 64, x == 0 ? ExtractOrder::kArbitrary : ExtractOrder::kRandom);
        got[x].insert(got[x].end(), part.begin(), part.end());
      }
    });
  }
  for (auto& t : inserters) t.join();
  for (auto& t : extractors) t.join();
  EXPECT_EQ(not_inserted.load(), 0u);
  const std::vector<uint64_t> rest = set.extract(n);
  got[0].insert(got[0].end(), rest.begin(), rest.end());
  std::unordered_set<uint64_t> seen;
  for (const std::vector<uint64_t>& part : got) {
    for (uint64_t k : part) ASSERT_TRUE(seen.insert(k).second) << "extracted twice: " << k;
  }
  EXPECT_EQ(seen.size(), n);
  EXPECT_EQ(set.size(), 0u);
  EXPECT_VALID(set);
}

// Growth while other threads insert and look up: keys stored before are found
// at every moment, and nothing inserted is lost.
TEST_P(ConcurrencyTest, GrowthUnderLoadLosesNothing) {
  const Param p = GetParam();
  HashSet<uint64_t> set(options_for(p, 64));
  const size_t n = scaled(300000, 20000);
  const std::vector<uint64_t> keys = distinct_keys(n + 1000, 41);
  const std::vector<uint64_t> early(keys.begin() + n, keys.end());
  set.insert(early);
  std::atomic<size_t> running{kWorkers};
  std::atomic<size_t> bad{0};
  std::vector<std::thread> threads;
  for (size_t w = 0; w < kWorkers; ++w) {
    threads.emplace_back([&, w] {
      const size_t b = n * w / kWorkers, e = n * (w + 1) / kWorkers;
      const size_t step = on_gpu(p) ? 10000 : 1;
      for (size_t i = b; i < e; i += step) {
        if (step == 1) {
          bad += set.insert_one(keys[i]) != Status::kInserted;
        } else {
          for (Status s : set.insert(std::span<const uint64_t>(keys.data() + i, std::min(step, e - i)))) {
            bad += s != Status::kInserted;
          }
        }
      }
      running.fetch_sub(1);
    });
  }
  size_t checks = 0;
  while (running.load() > 0) {
    for (Status s : set.find(early)) bad += s != Status::kFound;
    ++checks;
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(bad.load(), 0u) << checks << " checks";
  EXPECT_EQ(set.size(), n + early.size());
  for (Status s : set.find(keys)) ASSERT_EQ(s, Status::kFound);
  EXPECT_VALID(set);
}

// Growth off: concurrent inserters each get kInserted or kFull, nothing else,
// and the table holds exactly the keys reported inserted.
TEST_P(ConcurrencyTest, ExhaustionUnderConcurrencyIsExact) {
  const Param p = GetParam();
  HashSet<uint64_t> set(options_for(p, 2048, /*grow=*/false));
  const size_t n = 3 * set.capacity();
  const std::vector<uint64_t> keys = distinct_keys(n, 51);
  std::vector<Status> status(n);
  std::vector<std::thread> threads;
  for (size_t w = 0; w < kWorkers; ++w) {
    threads.emplace_back([&, w] {
      const size_t b = n * w / kWorkers, e = n * (w + 1) / kWorkers;
      if (on_gpu(p)) {
        set.insert(std::span<const uint64_t>(keys.data() + b, e - b), std::span<Status>(status.data() + b, e - b));
      } else {
        for (size_t i = b; i < e; ++i) status[i] = set.insert_one(keys[i]);
      }
    });
  }
  for (auto& t : threads) t.join();
  size_t inserted = 0;
  const std::vector<Status> found = set.find(keys);
  for (size_t i = 0; i < n; ++i) {
    ASSERT_TRUE(status[i] == Status::kInserted || status[i] == Status::kFull) << to_string(status[i]);
    inserted += status[i] == Status::kInserted;
    ASSERT_EQ(found[i], status[i] == Status::kInserted ? Status::kFound : Status::kNotFound);
  }
  EXPECT_EQ(set.size(), inserted);
  EXPECT_VALID(set);
}

INSTANTIATE_TEST_SUITE_P(Backends, ConcurrencyTest, ::testing::ValuesIn(params()), param_name);

}  // namespace
}  // namespace slamcast::hashing::testing
