#pragma once
// Anything that yields a sequence of RGB-D frames by position: a dataset on disk
// (Dataset, dataset.h) or the synthetic generator (SyntheticSequence), so that
// players, fusion tests and benchmarks take either.

#include <cstddef>
#include <vector>

#include "slamcast/core/camera.h"
#include "slamcast/core/thread_pool.h"
#include "slamcast/dataset/frame.h"

namespace slamcast::dataset {

class FrameSource {
 public:
  virtual ~FrameSource() = default;

  virtual size_t size() const = 0;
  virtual const Intrinsics& intrinsics() const = 0;
  // Frame i (0 <= i < size(), else kOutOfRange) into `frame`, whose buffers are
  // reused. Thread-safe: frames may be produced from several threads at once.
  virtual void read_into(size_t i, Frame& frame) const = 0;

  Frame read(size_t i) const {
    Frame f;
    read_into(i, f);
    return f;
  }

  // Every frame in memory, produced on `pool` (benchmarks load N frames this way).
  std::vector<Frame> read_all(ThreadPool& pool = ThreadPool::shared()) const {
    std::vector<Frame> frames(size());
    pool.parallel_for(0, size(), 1, [&](size_t begin, size_t end) {
      for (size_t i = begin; i < end; ++i) read_into(i, frames[i]);
    });
    return frames;
  }
};

}  // namespace slamcast::dataset
