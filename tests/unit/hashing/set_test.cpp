// HashSet semantics, one body per backend and layout.

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <unordered_set>

#include "slamcast/core/error.h"
#include "test_support.h"

namespace slamcast::hashing::testing {
namespace {

class SetTest : public ::testing::TestWithParam<Param> {};

TEST_P(SetTest, InsertFindEraseReportPerKey) {
  HashSet<uint64_t> set(options_for(GetParam(), 256));
  const std::vector<uint64_t> keys = {1, 2, 3, 2, 1000000007};
  EXPECT_EQ(set.insert(keys), (std::vector<Status>{Status::kInserted, Status::kInserted, Status::kInserted,
                                                    Status::kPresent, Status::kInserted}));
  EXPECT_EQ(set.size(), 4u);
  EXPECT_EQ(set.find(std::vector<uint64_t>{3, 4}), (std::vector<Status>{Status::kFound, Status::kNotFound}));
  EXPECT_EQ(set.contains(std::vector<uint64_t>{1, 5}), (std::vector<bool>{true, false}));
  EXPECT_EQ(set.erase(std::vector<uint64_t>{2, 2, 9}),
            (std::vector<Status>{Status::kErased, Status::kNotFound, Status::kNotFound}));
  EXPECT_EQ(set.size(), 3u);
  EXPECT_TRUE(set.contains_one(1));
  EXPECT_FALSE(set.contains_one(2));
  EXPECT_EQ(set.insert_one(2), Status::kInserted);
  EXPECT_EQ(set.erase_one(2), Status::kErased);
  std::vector<uint64_t> all = set.keys();
  std::sort(all.begin(), all.end());
  EXPECT_EQ(all, (std::vector<uint64_t>{1, 3, 1000000007}));
  EXPECT_VALID(set);
}

TEST_P(SetTest, ReservedKeysAreRejected) {
  HashSet<uint64_t> set(options_for(GetParam(), 64));
  const std::vector<uint64_t> keys = {~uint64_t{0}, ~uint64_t{0} - 1, ~uint64_t{0} - 2, ~uint64_t{0} - 3};
  EXPECT_EQ(set.insert(keys), (std::vector<Status>{Status::kInvalidKey, Status::kInvalidKey, Status::kInvalidKey,
                                                    Status::kInserted}));
  EXPECT_EQ(set.erase(std::vector<uint64_t>{~uint64_t{0}})[0], Status::kInvalidKey);
  EXPECT_EQ(set.insert_one(~uint64_t{0}), Status::kInvalidKey);
  EXPECT_FALSE(is_valid_key(BlockKey::invalid()));
  HashSet<BlockKey> blocks(options_for(GetParam(), 64));
  EXPECT_EQ(blocks.insert_one(BlockKey::invalid()), Status::kInvalidKey);
  EXPECT_EQ(blocks.insert_one(BlockKey(-5, 7, 1 << 19)), Status::kInserted);
  EXPECT_TRUE(blocks.contains_one(BlockKey(-5, 7, 1 << 19)));
  EXPECT_EQ(set.size(), 1u);
}

TEST_P(SetTest, MismatchedSpansAreInvalidArguments) {
  HashSet<uint64_t> set(options_for(GetParam(), 64));
  std::vector<uint64_t> keys = {1, 2};
  std::vector<Status> status(1);
  try {
    set.insert(keys, status);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
  }
  EXPECT_EQ(set.size(), 0u);
}

// Random batches with distinct keys per batch have a deterministic outcome:
// statuses and contents must match std::unordered_set after every round (and,
// off the CPU, a CPU table fed the same batches).
TEST_P(SetTest, RandomBatchesMatchUnorderedSet) {
  const size_t rounds = scaled(40, 6), batch = scaled(20000, 2000), range = scaled(60000, 6000);
  HashSet<uint64_t> set(options_for(GetParam(), 1024));
  Param cpu = GetParam();
  cpu.backend = Backend::kCpu;
  HashSet<uint64_t> reference(options_for(cpu, 1024));
  std::unordered_set<uint64_t> oracle;
  std::mt19937_64 rng(42);
  for (size_t round = 0; round < rounds; ++round) {
    std::vector<uint64_t> pool(range);
    for (size_t i = 0; i < range; ++i) pool[i] = i * 0x9E3779B97F4A7C15ull >> 2;
    std::shuffle(pool.begin(), pool.end(), rng);
    std::vector<SetOp<uint64_t>> ops(batch);
    std::vector<Status> expected(batch);
    for (size_t i = 0; i < batch; ++i) {
      const uint64_t k = pool[i];
      const unsigned r = rng() % 10;
      ops[i].key = k;
      const bool present = oracle.count(k) != 0;
      if (r < 4) {
        ops[i].kind = OpKind::kInsert;
        expected[i] = present ? Status::kPresent : Status::kInserted;
      } else if (r < 7) {
        ops[i].kind = OpKind::kErase;
        expected[i] = present ? Status::kErased : Status::kNotFound;
      } else {
        ops[i].kind = OpKind::kFind;
        expected[i] = present ? Status::kFound : Status::kNotFound;
      }
    }
    const std::vector<Status> got = set.apply(ops);
    ASSERT_EQ(got, expected) << "round " << round;
    if (GetParam().backend != Backend::kCpu) {
      ASSERT_EQ(reference.apply(ops), got);
    }
    for (size_t i = 0; i < batch; ++i) {
      if (ops[i].kind == OpKind::kInsert) oracle.insert(ops[i].key);
      if (ops[i].kind == OpKind::kErase) oracle.erase(ops[i].key);
    }
    ASSERT_EQ(set.size(), oracle.size());
    std::vector<uint64_t> all = set.keys();
    ASSERT_EQ(all.size(), oracle.size());
    for (uint64_t k : all) ASSERT_TRUE(oracle.count(k)) << k;
    const ValidationReport report = set.validate();
    ASSERT_TRUE(report.ok) << "round " << round << ": " << report.message;
  }
}

TEST_P(SetTest, GrowsWithoutLosingKeys) {
  HashSet<uint64_t> set(options_for(GetParam(), 64));
  const size_t n = scaled(200000, 20000);
  const std::vector<uint64_t> keys = distinct_keys(n, 7);
  const size_t initial = set.capacity();
  // In several calls, so that growth happens between and inside them.
  for (size_t b = 0; b < n; b += n / 7 + 1) {
    const std::span<const uint64_t> part(keys.data() + b, std::min(n - b, n / 7 + 1));
    for (Status s : set.insert(part)) ASSERT_EQ(s, Status::kInserted);
  }
  EXPECT_GT(set.capacity(), initial);
  EXPECT_EQ(set.size(), n);
  for (Status s : set.find(keys)) ASSERT_EQ(s, Status::kFound);
  EXPECT_VALID(set);
  set.rehash(set.capacity() * 2);
  EXPECT_EQ(set.size(), n);
  for (Status s : set.find(keys)) ASSERT_EQ(s, Status::kFound);
  EXPECT_VALID(set);
}

TEST_P(SetTest, ExhaustionIsReportedNotHidden) {
  HashSet<uint64_t> set(options_for(GetParam(), 256, /*grow=*/false));
  const std::vector<uint64_t> keys = distinct_keys(4 * set.capacity(), 11);
  const std::vector<Status> status = set.insert(keys);
  size_t inserted = 0, full = 0;
  for (Status s : status) {
    ASSERT_TRUE(s == Status::kInserted || s == Status::kFull) << to_string(s);
    (s == Status::kInserted ? inserted : full)++;
  }
  EXPECT_GT(full, 0u);
  EXPECT_EQ(set.size(), inserted);
  EXPECT_LE(inserted, set.capacity());
  const std::vector<Status> found = set.find(keys);
  for (size_t i = 0; i < keys.size(); ++i) {
    ASSERT_EQ(found[i], status[i] == Status::kInserted ? Status::kFound : Status::kNotFound) << i;
  }
  // Growth off also for single keys.
  const Status one = set.insert_one(0x7777777777ull);
  ASSERT_TRUE(one == Status::kInserted || one == Status::kFull) << to_string(one);
  EXPECT_EQ(set.contains_one(0x7777777777ull), one == Status::kInserted);
  EXPECT_VALID(set);
}

// Keys keep entering and leaving a table that may not grow: with lock-free
// insertion every key takes a fresh slot, so the host calls must rebuild the
// table at its size (never report kFull, never grow); with locked insertion
// erased slots are reused. The paper's layout keeps erased excess entries
// linked until it may grow, so there the churn may meet kFull: it must be
// reported per key, and every key that was inserted must stay exact.
TEST_P(SetTest, ErasedSlotsAreReclaimed) {
  const bool paper = GetParam().layout == Layout::kPaper;
  HashSet<uint64_t> set(options_for(GetParam(), 4096, /*grow=*/false));
  const size_t capacity = set.capacity();
  const std::vector<uint64_t> resident = distinct_keys(500, 21);
  set.insert(resident);
  const size_t rounds = scaled(30, 8);
  const std::vector<uint64_t> churn = distinct_keys(rounds * 2000, 22);
  for (size_t round = 0; round < rounds; ++round) {
    const std::span<const uint64_t> part(churn.data() + round * 2000, 2000);
    std::vector<Status> inserted;
    if (!on_gpu(GetParam()) && round % 3 == 2) {
      for (uint64_t k : part) inserted.push_back(set.insert_one(k));
    } else {
      inserted = set.insert(part);
    }
    size_t stored = 0;
    for (Status st : inserted) {
      if (paper) {
        ASSERT_TRUE(st == Status::kInserted || st == Status::kFull) << "round " << round << ": " << to_string(st);
      } else {
        ASSERT_EQ(st, Status::kInserted) << "round " << round;
      }
      stored += st == Status::kInserted;
    }
    ASSERT_EQ(set.size(), resident.size() + stored);
    const std::vector<Status> found = set.find(part);
    const std::vector<Status> erased = set.erase(part);
    for (size_t i = 0; i < part.size(); ++i) {
      const bool in = inserted[i] == Status::kInserted;
      ASSERT_EQ(found[i], in ? Status::kFound : Status::kNotFound) << "round " << round << " key " << i;
      ASSERT_EQ(erased[i], in ? Status::kErased : Status::kNotFound) << "round " << round << " key " << i;
    }
    ASSERT_EQ(set.capacity(), capacity);
    ASSERT_EQ(set.size(), resident.size());
    const ValidationReport report = set.validate();
    ASSERT_TRUE(report.ok) << "round " << round << ": " << report.message;
  }
  for (Status st : set.find(resident)) ASSERT_EQ(st, Status::kFound);
  // 60 000 insertions went through 4096 slots.
  EXPECT_EQ(set.capacity(), capacity);
}

// A million inserters of one key whose home bucket is full (on the GPU, about
// every thread in flight at once announces the displaced key in the home's
// control word before one of them places it), then a million erasers: one
// kInserted, one kErased, control words exact.
TEST_P(SetTest, ManyInsertersOfOneDisplacedKey) {
  const TableOptions options = options_for(GetParam(), 1 << 16, /*grow=*/false);
  HashSet<uint64_t> set(options);
  const std::vector<uint64_t> keys = colliding_keys(options, 6, 61);
  set.insert(std::span<const uint64_t>(keys.data(), 5));
  const std::vector<uint64_t> copies(scaled(1 << 20, 1 << 14), keys[5]);
  const std::vector<Status> inserted = set.insert(copies);
  EXPECT_EQ(std::count(inserted.begin(), inserted.end(), Status::kInserted), 1);
  EXPECT_EQ(std::count(inserted.begin(), inserted.end(), Status::kPresent), static_cast<long>(copies.size()) - 1);
  EXPECT_EQ(set.size(), keys.size());
  for (Status st : set.find(keys)) EXPECT_EQ(st, Status::kFound);
  EXPECT_VALID(set);
  const std::vector<Status> erased = set.erase(copies);
  EXPECT_EQ(std::count(erased.begin(), erased.end(), Status::kErased), 1);
  EXPECT_EQ(std::count(erased.begin(), erased.end(), Status::kNotFound), static_cast<long>(copies.size()) - 1);
  EXPECT_EQ(set.size(), keys.size() - 1);
  for (Status st : set.find(std::span<const uint64_t>(keys.data(), 5))) EXPECT_EQ(st, Status::kFound);
  EXPECT_VALID(set);
}

TEST_P(SetTest, ExtractRemovesEachKeyOnce) {
  HashSet<uint64_t> set(options_for(GetParam(), 4096));
  const size_t n = scaled(50000, 5000);
  const std::vector<uint64_t> keys = distinct_keys(n, 3);
  set.insert(keys);
  std::unordered_set<uint64_t> seen;
  const ExtractOrder orders[] = {ExtractOrder::kArbitrary, ExtractOrder::kRandom};
  size_t round = 0;
  while (!set.empty()) {
    const size_t want = round % 3 == 0 ? 17 : round % 3 == 1 ? 1000 : 20000;
    const size_t before = set.size();
    const std::vector<uint64_t> got = set.extract(want, orders[round % 2]);
    ASSERT_EQ(got.size(), std::min(want, before));
    for (uint64_t k : got) ASSERT_TRUE(seen.insert(k).second) << "extracted twice: " << k;
    ASSERT_EQ(set.size(), before - got.size());
    ++round;
  }
  EXPECT_EQ(seen.size(), n);
  EXPECT_TRUE(set.extract(10).empty());
  EXPECT_VALID(set);
}

TEST_P(SetTest, ClearEmptiesAndKeepsWorking) {
  HashSet<uint64_t> set(options_for(GetParam(), 1024));
  set.insert(distinct_keys(3000, 5));
  set.clear();
  EXPECT_EQ(set.size(), 0u);
  EXPECT_TRUE(set.keys().empty());
  EXPECT_EQ(set.insert_one(12), Status::kInserted);
  EXPECT_VALID(set);
}

TEST_P(SetTest, VoxelKeysWithDuplicates) {
  HashSet<BlockKey> set(options_for(GetParam(), 1024));
  const std::vector<BlockKey> keys = voxel_keys(scaled(200000, 20000), 9);
  std::unordered_set<BlockKey> oracle(keys.begin(), keys.end());
  const std::vector<Status> status = set.insert(keys);
  EXPECT_EQ(static_cast<size_t>(std::count(status.begin(), status.end(), Status::kInserted)), oracle.size());
  EXPECT_EQ(set.size(), oracle.size());
  for (BlockKey k : set.keys()) ASSERT_TRUE(oracle.count(k));
  EXPECT_VALID(set);
}

TEST_P(SetTest, MemoryPerSlot) {
  HashSet<uint64_t> set(options_for(GetParam(), 1 << 16));
  EXPECT_GE(set.capacity(), size_t{1} << 16);
  EXPECT_LE(static_cast<double>(set.memory_bytes()) / set.capacity(), 24.0);
  HashMap<uint64_t, uint32_t> map(options_for(GetParam(), 1 << 16));
  EXPECT_LE(static_cast<double>(map.memory_bytes()) / map.capacity(), 32.0);
}

TEST_P(SetTest, ViewNeedsTheTablesLayout) {
  HashSet<uint64_t> set(options_for(GetParam(), 64));
  try {
    if (GetParam().layout == Layout::kBuckets) {
      (void)set.view<Layout::kPaper>();
    } else {
      (void)set.view<Layout::kBuckets>();
    }
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition);
  }
}

INSTANTIATE_TEST_SUITE_P(Backends, SetTest, ::testing::ValuesIn(params()), param_name);

#if !SLAMCAST_TEST_CUDA
TEST(HashSetBackend, CudaWithoutDeviceIsUnavailable) {
  if (cuda_available()) GTEST_SKIP() << "a CUDA device is present";
  TableOptions o;
  o.backend = Backend::kCuda;
  try {
    HashSet<uint64_t> set(o);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnavailable);
  }
}

// A view never rebuilds: a key inserted and erased over and over through a
// lock-free table's view uses up the empty slots of its probe sequence and gets
// kFull, until the owner reclaims the erased slots. A locked table reuses them.
TEST(HashSetView, ChurnThroughAViewNeedsReclaim) {
  for (Insertion insertion : {Insertion::kLockFree, Insertion::kLocked}) {
    HashSet<uint64_t> set(TableOptions{.capacity = 1024, .insertion = insertion});
    SetView<uint64_t> view = set.view();
    size_t cycles = 0;
    for (; cycles < 5000; ++cycles) {
      const Status st = view.insert(77);
      if (st == Status::kFull) break;
      ASSERT_EQ(st, Status::kInserted);
      ASSERT_EQ(view.erase(77), Status::kErased);
    }
    if (insertion == Insertion::kLocked) {
      EXPECT_EQ(cycles, 5000u);
      EXPECT_FALSE(set.reclaim_erased());
      continue;
    }
    // At most 4 slots in each of the 128 buckets of the probe sequence.
    EXPECT_LE(cycles, 4u * 128u);
    EXPECT_FALSE(set.contains_one(77));
    EXPECT_EQ(set.size(), 0u);
    EXPECT_VALID(set);
    EXPECT_TRUE(set.reclaim_erased());
    EXPECT_FALSE(set.reclaim_erased());  // nothing left to reclaim
    view = set.view();
    EXPECT_EQ(view.insert(77), Status::kInserted);
    EXPECT_EQ(set.size(), 1u);
    EXPECT_VALID(set);
  }
}

// On the CPU backend the view runs on host threads.
TEST(HashSetView, HostThreadsUseTheView) {
  HashSet<uint64_t> set;
  SetView<uint64_t> view = set.view();
  EXPECT_EQ(view.insert(5), Status::kInserted);
  EXPECT_EQ(view.insert(5), Status::kPresent);
  EXPECT_TRUE(view.contains(5));
  EXPECT_EQ(set.size(), 1u);
  EXPECT_EQ(view.erase(5), Status::kErased);
  EXPECT_EQ(set.size(), 0u);
  EXPECT_VALID(set);
}
#endif

}  // namespace
}  // namespace slamcast::hashing::testing
