#pragma once
// Reading RGB-D datasets from disk (slamcast::dataset, needs OpenCV): open a
// folder, let the layout be detected (layout.h), read frames by position.
//
//   auto data = slamcast::dataset::open_dataset(path, {.stride = 10});
//   for (size_t i = 0; i < data.size(); ++i) fuse(data.read(i));

#include <cstddef>
#include <filesystem>
#include <vector>

#include "slamcast/dataset/frame.h"
#include "slamcast/dataset/frame_source.h"
#include "slamcast/dataset/layout.h"

namespace slamcast::dataset {

class Dataset : public FrameSource {
 public:
  explicit Dataset(DatasetIndex index);

  size_t size() const override { return index_.frames.size(); }
  const Intrinsics& intrinsics() const override { return index_.intrinsics; }
  DatasetLayout layout() const { return index_.layout; }
  const DatasetIndex& index() const { return index_; }

  // Decodes frame i of the slice (FrameSource::read / read_all use it).
  // Thread-safe. Throws kOutOfRange for i >= size(), kNotFound for a missing
  // image, kInvalidArgument (with the file name) for an image that does not
  // decode, 8-bit or multi-channel depth, or a size other than the intrinsics'.
  void read_into(size_t i, Frame& frame) const override;

 private:
  DatasetIndex index_;
};

// index_dataset() plus, when the intrinsics file gave no image size, the size of
// the first depth image.
Dataset open_dataset(const std::filesystem::path& root, const DatasetOptions& options = {});

}  // namespace slamcast::dataset
