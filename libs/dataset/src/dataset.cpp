#include "slamcast/dataset/dataset.h"

#include <opencv2/core.hpp>
#include <string>

#include "image_decode.h"
#include "text_file.h"

namespace slamcast::dataset {
namespace {

std::string size_text(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

}  // namespace

Dataset::Dataset(DatasetIndex index) : index_(std::move(index)) {
  if (!index_.intrinsics.valid()) {
    throw_error(ErrorCode::kInvalidArgument, "dataset " + detail::quoted(index_.root) + " has no valid intrinsics");
  }
  index_.depth_conversion.validate();
}

void Dataset::read_into(size_t i, Frame& frame) const {
  if (i >= size()) {
    throw_error(ErrorCode::kOutOfRange, "frame " + std::to_string(i) + " of a dataset slice of " + std::to_string(size()));
  }
  const FrameEntry& e = index_.frames[i];
  const Intrinsics& k = index_.intrinsics;
  cv::Mat raw = detail::decode_depth(e.depth);
  if (!raw.isContinuous()) raw = raw.clone();
  if (raw.cols != k.width || raw.rows != k.height) {
    throw_error(ErrorCode::kInvalidArgument, "depth image " + detail::quoted(e.depth) + " is " +
                                                 size_text(raw.cols, raw.rows) + ", the intrinsics say " +
                                                 size_text(k.width, k.height));
  }
  frame.depth.resize(raw.cols, raw.rows);
  index_.depth_conversion.to_metres(std::span<const uint16_t>(raw.ptr<uint16_t>(0), frame.depth.pixel_count()),
                                    frame.depth.pixels());
  if (e.color.empty()) {
    frame.color.resize(0, 0);
  } else {
    detail::decode_color_into(e.color, frame.color);
    if (frame.color.width() != k.width || frame.color.height() != k.height) {
      throw_error(ErrorCode::kInvalidArgument, "colour image " + detail::quoted(e.color) + " is " +
                                                   size_text(frame.color.width(), frame.color.height()) +
                                                   ", the depth image " + size_text(k.width, k.height));
    }
  }
  frame.index = e.index;
  frame.timestamp = e.timestamp;
  frame.intrinsics = k;
  frame.ground_truth = e.ground_truth;
}

Dataset open_dataset(const std::filesystem::path& root, const DatasetOptions& options) {
  DatasetIndex index = index_dataset(root, options);
  if (index.intrinsics.width == 0 || index.intrinsics.height == 0) {
    const cv::Mat first = detail::decode_depth(index.frames.front().depth);
    index.intrinsics.width = first.cols;
    index.intrinsics.height = first.rows;
  }
  return Dataset(std::move(index));
}

}  // namespace slamcast::dataset
