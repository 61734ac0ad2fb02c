// process() on the session's thread while other threads extract packages and
// read blocks and statistics (the network stage and a preview): every change
// still reaches the receiver once, and what it ends with is the model.
// Labels unit and tsan (CI runs it under ThreadSanitizer).

#include <gtest/gtest.h>

#include <atomic>
#include <thread>

#include "fusion_test_util.h"
#include "stream_receiver.h"

namespace slamcast::fusion {
namespace {

TEST(Concurrency, ExtractionAndReadsWhileProcessing) {
  dataset::SyntheticOptions so = test::synthetic_options(test::small_scale() ? 45 : 90, test::qvga());
  so.path.speed = 2.0f;  // blocks leave the view (swap-out) and come back (swap-in)
  const dataset::SyntheticSequence seq(so);
  std::vector<dataset::Frame> frames(seq.size());
  for (size_t i = 0; i < seq.size(); ++i) seq.render_into(i, frames[i]);

  FusionOptions o = test::cpu_options(0.02f);
  o.swap_out_frames = 3;
  o.prefetch_threshold = 100;
  o.prefetch_interval = 0.5;
  FusionPipeline pipeline(o);
  test::StreamReceiver receiver;
  std::atomic<bool> done{false};
  std::thread network([&] {
    Package p;
    while (!done.load()) {
      if (pipeline.extract_package(64, p) > 0) receiver.receive(p);
      std::this_thread::yield();
    }
  });
  std::atomic<size_t> reads{0};
  std::thread preview([&] {
    while (!done.load()) {
      // Nothing is deleted in this run: the block count never goes down.
      const size_t before = pipeline.block_count();
      size_t blocks = 0;
      pipeline.for_each_block([&](BlockKey, const TsdfBlock&) { ++blocks; });
      EXPECT_GE(blocks, before);
      const PipelineStats s = pipeline.stats();
      EXPECT_EQ(s.blocks, s.resident_blocks + s.host_blocks);
      reads += blocks > 0;
      std::this_thread::yield();
    }
  });
  for (const dataset::Frame& f : frames) ASSERT_TRUE(pipeline.process(f, f.ground_truth).integrated);
  done = true;
  network.join();
  preview.join();

  const PipelineStats s = pipeline.stats();
  EXPECT_GT(s.swapped_out, 0u);
  EXPECT_GT(s.swapped_in, 0u);
  EXPECT_GT(reads.load(), 0u);
  pipeline.finish();
  while (pipeline.stream_set_size() > 0) receiver.receive(pipeline.extract_package(97));
  EXPECT_EQ(receiver.repeats(), 0u) << "a block was sent again without a change";
  receiver.expect_model(pipeline.blocks());
  EXPECT_EQ(pipeline.stats().extracted, receiver.received());
}

}  // namespace
}  // namespace slamcast::fusion
