// HashMap semantics, one body per backend and layout.

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <unordered_map>

#include "test_support.h"

namespace slamcast::hashing::testing {
namespace {

class MapTest : public ::testing::TestWithParam<Param> {};

TEST_P(MapTest, ValuesFollowTheirKeys) {
  HashMap<uint64_t, uint32_t> map(options_for(GetParam(), 256));
  EXPECT_EQ(map.insert(std::vector<uint64_t>{1, 2, 1}, std::vector<uint32_t>{10, 20, 11}),
            (std::vector<Status>{Status::kInserted, Status::kInserted, Status::kPresent}));
  EXPECT_EQ(map.find_one(1), 10u);
  EXPECT_EQ(map.insert_or_assign(std::vector<uint64_t>{1, 3}, std::vector<uint32_t>{12, 30}),
            (std::vector<Status>{Status::kAssigned, Status::kInserted}));
  EXPECT_EQ(map.assign(std::vector<uint64_t>{2, 4}, std::vector<uint32_t>{21, 40}),
            (std::vector<Status>{Status::kAssigned, Status::kNotFound}));
  const FindResult<uint32_t> r = map.find(std::vector<uint64_t>{1, 2, 3, 4});
  EXPECT_EQ(r.status, (std::vector<Status>{Status::kFound, Status::kFound, Status::kFound, Status::kNotFound}));
  EXPECT_EQ(r.values[0], 12u);
  EXPECT_EQ(r.values[1], 21u);
  EXPECT_EQ(r.values[2], 30u);
  EXPECT_EQ(map.size(), 3u);
  EXPECT_EQ(map.insert_one(5, 50), Status::kInserted);
  EXPECT_EQ(map.insert_or_assign_one(5, 51), Status::kAssigned);
  EXPECT_EQ(map.assign_one(6, 60), Status::kNotFound);
  EXPECT_EQ(map.erase_one(5), Status::kErased);
  EXPECT_FALSE(map.find_one(5).has_value());
  auto items = map.items();
  std::sort(items.begin(), items.end());
  EXPECT_EQ(items, (std::vector<std::pair<uint64_t, uint32_t>>{{1, 12}, {2, 21}, {3, 30}}));
  EXPECT_VALID(map);
}

TEST_P(MapTest, FloatAndBlockKeyValues) {
  HashMap<BlockKey, float> map(options_for(GetParam(), 64));
  EXPECT_EQ(map.insert_one(BlockKey(1, 2, 3), 0.5f), Status::kInserted);
  EXPECT_EQ(map.find_one(BlockKey(1, 2, 3)), 0.5f);
  HashMap<uint64_t, uint64_t> wide(options_for(GetParam(), 64));
  EXPECT_EQ(wide.insert_one(7, ~uint64_t{0}), Status::kInserted);
  EXPECT_EQ(wide.find_one(7), ~uint64_t{0});
}

TEST_P(MapTest, RandomBatchesMatchUnorderedMap) {
  const size_t rounds = scaled(30, 5), batch = scaled(20000, 2000), range = scaled(50000, 5000);
  HashMap<uint64_t, uint32_t> map(options_for(GetParam(), 512));
  Param cpu = GetParam();
  cpu.backend = Backend::kCpu;
  HashMap<uint64_t, uint32_t> reference(options_for(cpu, 512));
  std::unordered_map<uint64_t, uint32_t> oracle;
  std::mt19937_64 rng(4242);
  std::vector<uint64_t> pool(range);
  for (size_t i = 0; i < range; ++i) pool[i] = (i + 1) * 0xC2B2AE3D27D4EB4Full >> 3;
  for (size_t round = 0; round < rounds; ++round) {
    std::shuffle(pool.begin(), pool.end(), rng);
    std::vector<MapOp<uint64_t, uint32_t>> ops(batch);
    std::vector<Status> expected(batch);
    std::vector<uint32_t> expected_values(batch, 0);
    for (size_t i = 0; i < batch; ++i) {
      const uint64_t k = pool[i];
      const auto it = oracle.find(k);
      const bool present = it != oracle.end();
      ops[i].key = k;
      ops[i].value = static_cast<uint32_t>(rng());
      switch (rng() % 4) {
        case 0:
          ops[i].kind = OpKind::kInsert;
          expected[i] = present ? Status::kPresent : Status::kInserted;
          break;
        case 1:
          ops[i].kind = OpKind::kInsertOrAssign;
          expected[i] = present ? Status::kAssigned : Status::kInserted;
          break;
        case 2:
          ops[i].kind = OpKind::kErase;
          expected[i] = present ? Status::kErased : Status::kNotFound;
          break;
        default:
          ops[i].kind = OpKind::kFind;
          expected[i] = present ? Status::kFound : Status::kNotFound;
          if (present) expected_values[i] = it->second;
      }
    }
    const FindResult<uint32_t> got = map.apply(ops);
    ASSERT_EQ(got.status, expected) << "round " << round;
    for (size_t i = 0; i < batch; ++i) {
      if (ops[i].kind == OpKind::kFind) {
        ASSERT_EQ(got.values[i], expected_values[i]);
      }
    }
    if (GetParam().backend != Backend::kCpu) {
      ASSERT_EQ(reference.apply(ops).status, got.status);
    }
    for (size_t i = 0; i < batch; ++i) {
      const auto& op = ops[i];
      if (op.kind == OpKind::kInsert) oracle.emplace(op.key, op.value);
      if (op.kind == OpKind::kInsertOrAssign) oracle[op.key] = op.value;
      if (op.kind == OpKind::kErase) oracle.erase(op.key);
    }
    ASSERT_EQ(map.size(), oracle.size());
    for (const auto& [k, v] : map.items()) {
      const auto it = oracle.find(k);
      ASSERT_NE(it, oracle.end());
      ASSERT_EQ(it->second, v);
    }
    const ValidationReport report = map.validate();
    ASSERT_TRUE(report.ok) << "round " << round << ": " << report.message;
  }
}

// Churn in a map that may not grow (see SetTest.ErasedSlotsAreReclaimed):
// values of keys stored throughout survive every rebuild, churned keys keep
// the value of their last assignment; in the paper's layout a churned key may
// get kFull, reported per key, and is then absent everywhere.
TEST_P(MapTest, ErasedSlotsAreReclaimedKeepingValues) {
  const bool paper = GetParam().layout == Layout::kPaper;
  HashMap<uint64_t, uint32_t> map(options_for(GetParam(), 2048, /*grow=*/false));
  const size_t capacity = map.capacity();
  const std::vector<uint64_t> resident = distinct_keys(300, 31);
  std::vector<uint32_t> resident_values(resident.size());
  for (size_t i = 0; i < resident.size(); ++i) resident_values[i] = static_cast<uint32_t>(i * 7 + 1);
  map.insert(resident, resident_values);
  const size_t rounds = scaled(20, 6);
  const std::vector<uint64_t> churn = distinct_keys(rounds * 1000, 32);
  for (size_t round = 0; round < rounds; ++round) {
    const std::vector<uint64_t> part(churn.begin() + round * 1000, churn.begin() + (round + 1) * 1000);
    std::vector<uint32_t> first(part.size()), second(part.size());
    for (size_t i = 0; i < part.size(); ++i) {
      first[i] = static_cast<uint32_t>(round * 100000 + i);
      second[i] = first[i] ^ 0x5555u;
    }
    const std::vector<Status> inserted = map.insert_or_assign(part, first);
    for (Status st : inserted) {
      if (paper) {
        ASSERT_TRUE(st == Status::kInserted || st == Status::kFull) << "round " << round << ": " << to_string(st);
      } else {
        ASSERT_EQ(st, Status::kInserted) << "round " << round;
      }
    }
    const std::vector<Status> assigned = map.assign(part, second);
    const FindResult<uint32_t> found = map.find(part);
    const std::vector<Status> erased = map.erase(part);
    for (size_t i = 0; i < part.size(); ++i) {
      const bool in = inserted[i] == Status::kInserted;
      ASSERT_EQ(assigned[i], in ? Status::kAssigned : Status::kNotFound) << "round " << round << " key " << i;
      ASSERT_EQ(found.status[i], in ? Status::kFound : Status::kNotFound) << "round " << round << " key " << i;
      if (in) {
        ASSERT_EQ(found.values[i], second[i]);
      }
      ASSERT_EQ(erased[i], in ? Status::kErased : Status::kNotFound) << "round " << round << " key " << i;
    }
    ASSERT_EQ(map.capacity(), capacity);
    const ValidationReport report = map.validate();
    ASSERT_TRUE(report.ok) << "round " << round << ": " << report.message;
  }
  const FindResult<uint32_t> found = map.find(resident);
  for (size_t i = 0; i < resident.size(); ++i) {
    ASSERT_EQ(found.status[i], Status::kFound);
    ASSERT_EQ(found.values[i], resident_values[i]);
  }
  EXPECT_EQ(map.size(), resident.size());
}

TEST_P(MapTest, ExtractReturnsValues) {
  HashMap<uint64_t, uint32_t> map(options_for(GetParam(), 1024));
  const std::vector<uint64_t> keys = distinct_keys(scaled(30000, 3000), 13);
  std::vector<uint32_t> values(keys.size());
  for (size_t i = 0; i < keys.size(); ++i) values[i] = static_cast<uint32_t>(keys[i] * 3);
  map.insert(keys, values);
  size_t total = 0;
  std::unordered_set<uint64_t> seen;
  while (!map.empty()) {
    for (const auto& [k, v] : map.extract(777, ExtractOrder::kRandom)) {
      ASSERT_EQ(v, static_cast<uint32_t>(k * 3));
      ASSERT_TRUE(seen.insert(k).second);
      ++total;
    }
  }
  EXPECT_EQ(total, keys.size());
  EXPECT_VALID(map);
}

TEST_P(MapTest, GrowsKeepingValues) {
  HashMap<uint64_t, uint64_t> map(options_for(GetParam(), 64));
  const std::vector<uint64_t> keys = distinct_keys(scaled(100000, 10000), 17);
  std::vector<uint64_t> values(keys.size());
  for (size_t i = 0; i < keys.size(); ++i) values[i] = ~keys[i];
  for (Status s : map.insert(keys, values)) ASSERT_EQ(s, Status::kInserted);
  const FindResult<uint64_t> r = map.find(keys);
  for (size_t i = 0; i < keys.size(); ++i) {
    ASSERT_EQ(r.status[i], Status::kFound);
    ASSERT_EQ(r.values[i], ~keys[i]);
  }
  EXPECT_VALID(map);
}

// The view's lookup for a table nobody changes agrees with find() on every
// kind of key: in its home bucket, displaced along the probe sequence (a table
// filled to the brim), erased, and never stored.
TEST_P(MapTest, UnchangingLookupsMatchFind) {
  if (on_gpu(GetParam())) GTEST_SKIP() << "host threads read only CPU tables (device_view_test covers the GPU)";
  HashMap<uint64_t, uint32_t> map(options_for(GetParam(), 4096, /*grow=*/false));
  const std::vector<uint64_t> keys = distinct_keys(map.capacity() * 9 / 10, 41);
  std::vector<uint32_t> values(keys.size());
  for (size_t i = 0; i < keys.size(); ++i) values[i] = static_cast<uint32_t>(i * 5 + 3);
  map.insert(keys, values);
  const std::vector<uint64_t> erased(keys.begin(), keys.begin() + keys.size() / 4);
  map.erase(erased);
  std::vector<uint64_t> probes = keys;
  const std::vector<uint64_t> absent = distinct_keys(2000, 42);
  probes.insert(probes.end(), absent.begin(), absent.end());
  const FindResult<uint32_t> want = map.find(probes);
  const auto lookup = [&](uint64_t key, uint32_t* value) {
    return GetParam().layout == Layout::kPaper ? map.view<Layout::kPaper>().find_unchanging(key, value)
                                               : map.view().find_unchanging(key, value);
  };
  size_t found = 0;
  for (size_t i = 0; i < probes.size(); ++i) {
    uint32_t value = 0;
    const bool hit = lookup(probes[i], &value);
    ASSERT_EQ(hit, want.status[i] == Status::kFound) << "key " << i;
    if (hit) {
      ASSERT_EQ(value, want.values[i]) << "key " << i;
      ++found;
    }
  }
  EXPECT_EQ(found, map.size());
  EXPECT_EQ(found, keys.size() - erased.size());
}

INSTANTIATE_TEST_SUITE_P(Backends, MapTest, ::testing::ValuesIn(params()), param_name);

}  // namespace
}  // namespace slamcast::hashing::testing
