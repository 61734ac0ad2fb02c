// The stream set: swapped-out blocks and prefetched visible blocks are queued
// once per change; extraction hands out their state at that moment; after
// finish() a receiver has exactly the reconstruction's blocks; queue_all_blocks()
// hands out the whole model again.

#include <gtest/gtest.h>

#include <map>
#include <random>
#include <set>

#include "fusion_test_util.h"
#include "stream_receiver.h"

namespace slamcast::fusion {
namespace {

dataset::SyntheticOptions looping_path(size_t frames) {
  dataset::SyntheticOptions so = test::synthetic_options(frames, test::qvga());
  so.path.speed = 2.0f;  // about one loop of the room in 5 s: blocks leave and come back
  return so;
}

TEST(StreamSet, EveryChangeReachesTheStreamSetOnce) {
  const dataset::SyntheticSequence seq(looping_path(test::small_scale() ? 40 : 200));
  FusionOptions o = test::cpu_options(0.02f);
  o.swap_out_frames = 4;
  o.prefetch_threshold = 200;
  o.prefetch_interval = 1.0;
  FusionPipeline pipeline(o);
  test::StreamReceiver receiver;
  std::mt19937 rng(5);
  size_t prefetches = 0;
  for (size_t i = 0; i < seq.size(); ++i) {
    const dataset::Frame f = seq.render(i);
    const FrameResult r = pipeline.process(f, f.ground_truth);
    ASSERT_TRUE(r.integrated);
    prefetches += r.prefetched;
    // The network stage takes a package now and then, of varying size.
    if (i % 3 == 0) receiver.receive(pipeline.extract_package(std::uniform_int_distribution<size_t>(1, 400)(rng)));
  }
  const PipelineStats s = pipeline.stats();
  EXPECT_GT(s.swapped_out, 0u);
  EXPECT_GT(s.swapped_in, 0u);
  EXPECT_GT(prefetches, 0u);
  EXPECT_GT(receiver.packages(), 0u);
  pipeline.finish();
  while (pipeline.stream_set_size() > 0) receiver.receive(pipeline.extract_package(97));
  EXPECT_EQ(receiver.repeats(), 0u) << "a block was sent again without a change";
  receiver.expect_model(pipeline.blocks());
  EXPECT_EQ(pipeline.stats().extracted, receiver.received());
  // Nothing changed since: nothing more to send.
  EXPECT_EQ(pipeline.finish(), 0u);
}

// A capture whose scene moves to another model server: queue_all_blocks() makes extraction
// hand out the whole model once more (resident and swapped-out blocks, streamed before or
// not), so a receiver that starts then ends with exactly the reconstruction's blocks.
TEST(StreamSet, QueueAllBlocksHandsOutTheWholeModel) {
  const size_t frames = test::small_scale() ? 40 : 120;
  const dataset::SyntheticSequence seq(looping_path(frames));
  FusionOptions o = test::cpu_options(0.02f);
  o.swap_out_frames = 4;
  FusionPipeline pipeline(o);
  test::StreamReceiver old_owner, new_owner, snapshot;
  test::StreamReceiver* receiver = &old_owner;
  std::mt19937 rng(7);
  bool reset_done = false;
  for (size_t i = 0; i < seq.size(); ++i) {
    const dataset::Frame f = seq.render(i);
    ASSERT_TRUE(pipeline.process(f, f.ground_truth).integrated);
    if (i % 3 == 0) receiver->receive(pipeline.extract_package(std::uniform_int_distribution<size_t>(1, 300)(rng)));
    if (i == frames / 2) {
      // Most blocks were streamed to the old owner already; some are in host storage.
      const PipelineStats s = pipeline.stats();
      ASSERT_GT(s.host_blocks, 0u);
      ASSERT_GT(s.resident_blocks, 0u);
      ASSERT_GT(old_owner.received(), 0u);
      EXPECT_EQ(pipeline.queue_all_blocks(), pipeline.block_count());
      receiver = &new_owner;
    }
    if (i == frames / 2 + 5) {
      // A reset after the move: its blocks must not survive at the new owner.
      const std::vector<BlockKey> removed = pipeline.reset_visible();
      ASSERT_FALSE(removed.empty());
      new_owner.remove(removed);
      reset_done = true;
    }
  }
  ASSERT_TRUE(reset_done);
  pipeline.finish();
  while (pipeline.stream_set_size() > 0) new_owner.receive(pipeline.extract_package(113));
  new_owner.expect_model(pipeline.blocks());

  // With nothing changed since, the whole model comes out again, block for block.
  EXPECT_EQ(pipeline.stream_set_size(), 0u);
  EXPECT_EQ(pipeline.queue_all_blocks(), pipeline.block_count());
  while (pipeline.stream_set_size() > 0) snapshot.receive(pipeline.extract_package(251));
  EXPECT_EQ(snapshot.received(), pipeline.block_count()) << "each block once";
  snapshot.expect_model(pipeline.blocks());
  EXPECT_EQ(pipeline.finish(), 0u) << "extraction cleared what queue_all_blocks queued";
}

TEST(StreamSet, BlocksChangedAfterStreamingAreQueuedAgain) {
  FusionOptions o = test::cpu_options(0.02f);
  FusionPipeline pipeline(o);
  dataset::Frame wall;
  wall.intrinsics = test::qvga();
  wall.depth.resize(wall.intrinsics.width, wall.intrinsics.height, 1.0f);
  pipeline.process(wall, Pose::identity());
  const size_t blocks = pipeline.block_count();
  EXPECT_EQ(pipeline.stream_set_size(), 0u) << "visible blocks wait for prefetch or finish";
  EXPECT_EQ(pipeline.finish(), blocks);
  EXPECT_EQ(pipeline.finish(), blocks) << "queued twice, stored once";
  EXPECT_EQ(pipeline.extract_package(blocks + 10).size(), blocks);
  EXPECT_EQ(pipeline.finish(), 0u) << "unchanged since extraction";
  // A second look changes every block with an observed voxel (weight 1 -> 2);
  // blocks the band only grazes between voxel centres stay as they are.
  size_t observed = 0;
  for (const BlockRecord& b : pipeline.blocks()) {
    bool any = false;
    for (const TsdfVoxel& v : b.block.voxels) any |= v.observed();
    observed += any;
  }
  ASSERT_GT(observed, blocks / 2);
  pipeline.process(wall, Pose::identity());
  EXPECT_EQ(pipeline.finish(), observed);
  const Package p = pipeline.extract_package(blocks);
  ASSERT_EQ(p.size(), observed);
  for (const TsdfBlock& b : p.blocks) {
    bool seen_twice = false;
    for (const TsdfVoxel& v : b.voxels) seen_twice |= v.weight == 2.0f;
    EXPECT_TRUE(seen_twice);
  }
  EXPECT_TRUE(pipeline.extract_package(10).empty());
  EXPECT_TRUE(pipeline.extract_package(0).empty());
}

TEST(StreamSet, PrefetchQueuesTheVisibleBlocksByTheRule) {
  FusionOptions o = test::cpu_options(0.02f);
  o.prefetch_threshold = 10;
  o.prefetch_interval = 5.0;
  FusionPipeline pipeline(o);
  dataset::Frame wall;
  wall.intrinsics = test::qvga();
  wall.depth.resize(wall.intrinsics.width, wall.intrinsics.height, 1.0f);
  // 1 frame per second; the set stays empty, so the EMA is 0 < 10 throughout:
  // prefetch at t = 5 and t = 10 (5 s after the session start and after each other).
  std::vector<int> fired;
  for (int t = 0; t <= 11; ++t) {
    wall.timestamp = t;
    const FrameResult r = pipeline.process(wall, Pose::identity());
    if (r.prefetched) {
      fired.push_back(t);
      EXPECT_EQ(pipeline.stream_set_size(), r.visible_blocks);
      pipeline.extract_package(1u << 20);
    }
  }
  EXPECT_EQ(fired, (std::vector<int>{5, 10}));
}

}  // namespace
}  // namespace slamcast::fusion
