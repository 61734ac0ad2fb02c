#pragma once
// What a model server keeps of the packages it receives: the latest voxels per
// block, and how often a block came again with voxels identical to its last
// delivery (a queueing without a change).

#include <gtest/gtest.h>

#include <map>
#include <vector>

#include "slamcast/fusion/pipeline.h"

namespace slamcast::fusion::test {

class StreamReceiver {
 public:
  void receive(const Package& p) {
    if (p.empty()) return;
    ++packages_;
    for (size_t i = 0; i < p.size(); ++i) {
      ++received_;
      auto [it, fresh] = model_.try_emplace(p.keys[i], p.blocks[i]);
      if (!fresh) {
        if (it->second == p.blocks[i]) ++repeats_;
        it->second = p.blocks[i];
      }
    }
  }

  // Blocks deleted by a reset.
  void remove(const std::vector<BlockKey>& keys) {
    for (BlockKey key : keys) model_.erase(key);
  }

  // The receiver holds exactly these blocks with these voxels.
  void expect_model(const std::vector<BlockRecord>& blocks) const {
    EXPECT_EQ(model_.size(), blocks.size());
    size_t missing = 0, stale = 0;
    for (const BlockRecord& b : blocks) {
      const auto it = model_.find(b.key);
      if (it == model_.end()) {
        ++missing;
      } else if (!(it->second == b.block)) {
        ++stale;
      }
    }
    EXPECT_EQ(missing, 0u) << "blocks never streamed";
    EXPECT_EQ(stale, 0u) << "blocks whose last change was not streamed";
  }

  size_t packages() const { return packages_; }
  size_t received() const { return received_; }
  size_t repeats() const { return repeats_; }

 private:
  std::map<BlockKey, TsdfBlock> model_;
  size_t packages_ = 0, received_ = 0, repeats_ = 0;
};

}  // namespace slamcast::fusion::test
