// The model server's parts without sockets: generation journal, delivery bookkeeping, the
// frustum test, a scene's publishing rules and the storage format's failure modes.

#include <gtest/gtest.h>

#include <bit>
#include <filesystem>
#include <fstream>

#include "slamcast/mc/convert.h"
#include "slamcast/model_server/frustum.h"
#include "slamcast/model_server/journal.h"
#include "slamcast/model_server/scene.h"
#include "slamcast/model_server/session.h"
#include "slamcast/model_server/storage.h"
#include "support.h"
#include "test_support.h"

namespace slamcast::test {
namespace {

using model_server::GenerationJournal;
using model_server::Session;

std::vector<BlockKey> keys_of(std::initializer_list<int> xs) {
  std::vector<BlockKey> keys;
  for (int x : xs) keys.emplace_back(x, 0, 0);
  return keys;
}

TEST(JournalTest, WalksFromTheCursorAndCompactsKeepingCursorsInPlace) {
  GenerationJournal journal;
  journal.append(keys_of({1, 2, 3, 1, 4, 2, 5}));
  std::set<uint64_t> wanted = {BlockKey(2, 0, 0).packed(), BlockKey(4, 0, 0).packed(), BlockKey(5, 0, 0).packed()};
  uint64_t cursor = 0;
  std::vector<int> taken;
  auto take = [&](BlockKey k) {
    if (!wanted.erase(k.packed())) return false;
    taken.push_back(k.x());
    return true;
  };
  EXPECT_EQ(journal.walk(cursor, 2, take), 2u);
  EXPECT_EQ(taken, (std::vector<int>{2, 4}));
  EXPECT_EQ(cursor, 5u);  // past the entry of 4

  // Live keys 1..4; the newest entry of each stays: [3, 1, 4, 2] (5 is dead).
  uint64_t other = 3;  // at the second entry of 1
  uint64_t* cursors[] = {&cursor, &other};
  journal.compact([](BlockKey k) { return k.x() != 5; }, cursors);
  EXPECT_EQ(journal.size(), 4u);
  EXPECT_EQ(cursor, 3u);  // before the entry of 2 (old index 5)
  EXPECT_EQ(other, 1u);   // before the entry of 1 (old index 3)
  wanted = {BlockKey(1, 0, 0).packed(), BlockKey(2, 0, 0).packed()};
  taken.clear();
  EXPECT_EQ(journal.walk(other, 10, take), 2u);
  EXPECT_EQ(taken, (std::vector<int>{1, 2}));
  EXPECT_EQ(other, 4u);
}

TEST(SessionTest, UnacknowledgedBatchesGoBackOnResumption) {
  Session session("s", 1, 0, 100);
  EXPECT_EQ(session.record_batch(keys_of({1, 2})), 1u);
  EXPECT_EQ(session.record_batch(keys_of({3})), 2u);
  EXPECT_EQ(session.record_batch(keys_of({4, 5})), 3u);
  session.acknowledge(1);
  EXPECT_EQ(session.unacknowledged_keys(), 3u);
  const auto back = session.take_unacknowledged(2);  // the client applied up to 2
  EXPECT_EQ(back, keys_of({4, 5}));
  EXPECT_EQ(session.unacknowledged_keys(), 0u);
  EXPECT_EQ(session.record_batch(keys_of({6})), 4u);  // numbering goes on across calls

  // A client that never acknowledges: the oldest batches count as delivered beyond the bound.
  std::vector<BlockKey> big(Session::kMaxUnacknowledgedKeys / 2 + 1, BlockKey(7, 0, 0));
  session.record_batch(big);
  session.record_batch(big);
  session.record_batch(big);
  EXPECT_LE(session.unacknowledged_keys(), Session::kMaxUnacknowledgedKeys);
}

TEST(SessionTest, ExpiryIsDecidedOnceAgainstAttaching) {
  using model_server::Clock;
  using model_server::ExploreStream;
  const auto ttl = std::chrono::minutes(10);
  // A new session is not expired while its first call attaches (filling its set takes a while
  // for a large model, and housekeeping used to remove it in between: it then never heard of a
  // change again).
  Session fresh("f", 1, 0, 100);
  EXPECT_FALSE(fresh.expired(Clock::now(), ttl));
  EXPECT_FALSE(fresh.retire_if_expired(Clock::now(), ttl));

  // Housekeeping and a resuming call race: the one that decides first wins, never both.
  Session session("s", 2, 0, 100);
  std::shared_ptr<ExploreStream> previous;
  ASSERT_TRUE(session.attach(nullptr, previous));
  const auto left = Clock::now();
  ASSERT_TRUE(session.detach(nullptr, left));
  EXPECT_FALSE(session.retire_if_expired(left + ttl / 2, ttl));
  ASSERT_TRUE(session.attach(nullptr, previous));  // resumed in time: attached sessions never expire
  EXPECT_FALSE(session.retire_if_expired(left + 2 * ttl, ttl));
  ASSERT_TRUE(session.detach(nullptr, left));
  EXPECT_TRUE(session.retire_if_expired(left + 2 * ttl, ttl));
  EXPECT_FALSE(session.attach(nullptr, previous)) << "a retired session must not be resumed";
  EXPECT_FALSE(session.attached());
  EXPECT_TRUE(session.expired(left, ttl));
}

TEST(SessionTest, AFreshSetIsTheSmallestTableThatHoldsTheModel) {
  // 10 bytes per slot (key + a quarter of a bucket's control word) in power-of-two tables:
  // a full set costs 10 / load bytes per key, under 16 whenever the model fills 5/8 of one.
  for (size_t blocks : {1000u, 20000u, 30000u, 50000u, 60000u, 100000u}) {
    Session session("s", 1, 0, blocks);
    std::vector<BlockKey> keys;
    for (size_t i = 0; i < blocks; ++i) keys.emplace_back(static_cast<int>(i % 97), static_cast<int>(i / 97), 3);
    session.pending().insert(keys);
    EXPECT_EQ(session.pending().size(), blocks);
    const size_t smallest = std::bit_ceil(static_cast<size_t>(static_cast<double>(blocks) * 1.05));
    EXPECT_EQ(session.pending().capacity(), std::max<size_t>(smallest, 1024)) << blocks;
    const double per_key = static_cast<double>(session.pending().memory_bytes()) / static_cast<double>(blocks);
    if (static_cast<double>(blocks) >= 0.625 * static_cast<double>(smallest)) {
      EXPECT_LE(per_key, 16.0) << blocks;
    }
    EXPECT_LE(per_key, 21.0) << blocks;
  }
}

TEST(FrustumTest, VisibleBlocksAreInFrontAndInsideTheImage) {
  const Intrinsics intrinsics{640, 480, 500, 500, 319.5f, 239.5f};
  const model_server::BlockFrustum frustum(Pose::identity(), intrinsics, 0.1f, 4.0f, 0.01f);
  auto block_at = [](float x, float y, float z) {
    return BlockKey(static_cast<int>(std::floor(x / 0.08f)), static_cast<int>(std::floor(y / 0.08f)),
                    static_cast<int>(std::floor(z / 0.08f)));
  };
  EXPECT_TRUE(frustum.visible(block_at(0, 0, 2)));
  EXPECT_FALSE(frustum.visible(block_at(0, 0, -1)));  // behind
  EXPECT_FALSE(frustum.visible(block_at(0, 0, 6)));   // beyond far
  EXPECT_FALSE(frustum.visible(block_at(3, 0, 1)));   // far right of the image
  EXPECT_TRUE(frustum.visible(block_at(0.6f, 0.4f, 1)));
  // A flipped y axis (ICL-NUIM) flips the vertical range.
  const model_server::BlockFrustum flipped(Pose::identity(), Intrinsics{640, 480, 500, -500, 319.5f, 239.5f}, 0.1f,
                                           4.0f, 0.01f);
  EXPECT_TRUE(flipped.visible(block_at(0, 0.4f, 1)));
  EXPECT_THROW(model_server::BlockFrustum(Pose::identity(), intrinsics, 2.0f, 1.0f, 0.01f), Error);
}

TEST(SceneTest, OnlyChangedBlocksArePublishedAndSessionsLearnOfLostSurfaces) {
  ThreadPool pool(3);
  model_server::Scene scene({"unit", kVoxel, kTruncation}, {}, pool, {});
  const TsdfMap model = make_model(41);
  std::vector<BlockKey> keys;
  std::vector<TsdfBlock> blocks;
  for (const auto& [k, b] : model) keys.emplace_back(k), blocks.push_back(b);
  const size_t published = scene.apply_blocks(keys, blocks);
  EXPECT_EQ(scene.surface_block_count(), convert_model(model).size());
  EXPECT_GE(published, scene.surface_block_count());
  const uint64_t version = scene.model_version();

  auto session = scene.create_session("a", 1);
  EXPECT_EQ(session->pending().size(), scene.surface_block_count());
  {
    std::lock_guard lock(session->take_mutex());
    scene.take_keys(*session, 1 << 20, model_server::Strategy::kGenerationOrder, nullptr);
  }
  EXPECT_TRUE(session->pending().empty());

  // The same blocks again: no MC block changes, nothing is published or queued.
  EXPECT_EQ(scene.apply_blocks(keys, blocks), 0u);
  EXPECT_EQ(scene.model_version(), version);
  EXPECT_TRUE(session->pending().empty());

  // A surface block that loses its surface (all voxels far in front) is queued for the session
  // that holds it, as a removal; a session created afterwards never hears of it.
  BlockKey surface_key;
  for (const auto& [k, b] : convert_model(model)) {
    surface_key = BlockKey(k);
    break;
  }
  // (its cubes reach into the neighbours in positive direction: empty those too).
  TsdfBlock empty;
  for (auto& v : empty.voxels) v = TsdfVoxel{1.0f, 1.0f, 0, 0, 0, 0};
  std::vector<BlockKey> emptied;
  for (int i = 0; i < 8; ++i) {
    const BlockKey k(surface_key.coord() + mc::neighbour_offset(i));
    if (model.count(k.packed())) emptied.push_back(k);
  }
  ASSERT_GT(scene.apply_blocks(emptied, std::vector<TsdfBlock>(emptied.size(), empty)), 0u);
  EXPECT_TRUE(session->pending().contains_one(surface_key));
  const auto record = scene.mc_record(surface_key);
  ASSERT_TRUE(record);
  EXPECT_FALSE(record->surface());
  EXPECT_GT(record->surface_until(), session->base_version());
  auto later = scene.create_session("b", 2);
  EXPECT_FALSE(later->pending().contains_one(surface_key));
  EXPECT_LE(record->surface_until(), later->base_version());
}

TEST(StorageTest, CorruptSnapshotsAreDataLossNotSilentlyEmptyScenes) {
  TempDir dir;
  const std::filesystem::path scene_dir = std::filesystem::path(dir.path()) / "x";
  {
    auto storage = model_server::SceneStorage::create(scene_dir, {"x", kVoxel, kTruncation});
    model_server::LogRecord record;
    record.type = model_server::LogRecord::Type::kEnd;
    record.source_id = "s";
    record.sequence = 1;
    storage->append(record);
    storage->sync();
    const auto cut = storage->start_snapshot({{"s", 1}}, model_server::SceneState{}, {"kinect", "first camera"});
    const TsdfMap model = make_model(42);
    bool given = false;
    storage->write_snapshot(cut, [&](std::vector<BlockKey>& keys, std::vector<TsdfBlock>& blocks) {
      if (given) return false;
      for (const auto& [k, b] : model) keys.emplace_back(k), blocks.push_back(b);
      given = true;
      return true;
    });
    // The capture as it was later: a record after the snapshot.
    model_server::LogRecord capture;
    capture.type = model_server::LogRecord::Type::kCapture;
    capture.capture = {"kinect", std::string("later\0camera", 12)};
    storage->append(capture);
    storage->sync();
  }
  EXPECT_THROW(model_server::SceneStorage::create(scene_dir, {"x", kVoxel, kTruncation}), Error);
  size_t blocks = 0;
  std::vector<model_server::CaptureInfo> captures;
  model_server::RecoveryVisitor visitor;
  visitor.snapshot_blocks = [&](std::vector<BlockKey>& keys, std::vector<TsdfBlock>&) { blocks += keys.size(); };
  visitor.snapshot_capture = [&](const model_server::CaptureInfo& capture) { captures.push_back(capture); };
  visitor.record = [&](model_server::LogRecord& record) {
    if (record.type == model_server::LogRecord::Type::kCapture) captures.push_back(record.capture);
  };
  model_server::RecoveryReport report;
  model_server::SceneStorage::open(scene_dir, visitor, &report);
  EXPECT_EQ(blocks, make_model(42).size());
  EXPECT_EQ(report.snapshot_sources.at("s"), 1u);
  ASSERT_EQ(captures.size(), 2u);
  EXPECT_EQ(captures[0], (model_server::CaptureInfo{"kinect", "first camera"}));
  EXPECT_EQ(captures[1], (model_server::CaptureInfo{"kinect", std::string("later\0camera", 12)}));
  visitor.snapshot_capture = nullptr;
  visitor.record = nullptr;

  // Flip a byte inside the snapshot: refusing to start beats serving half a scene.
  std::filesystem::path snapshot;
  for (const auto& e : std::filesystem::directory_iterator(scene_dir)) {
    if (e.path().extension() == ".snap") snapshot = e.path();
  }
  ASSERT_FALSE(snapshot.empty());
  {
    std::fstream f(snapshot, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(std::filesystem::file_size(snapshot) / 2));
    f.put('\x55');
  }
  try {
    model_server::SceneStorage::open(scene_dir, visitor);
    ADD_FAILURE() << "a corrupt snapshot was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kDataLoss);
  }
}

}  // namespace
}  // namespace slamcast::test
