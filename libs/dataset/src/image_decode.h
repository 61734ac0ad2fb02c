#pragma once
// OpenCV decoding shared by image_io.cpp and dataset.cpp (errors as in image_io.h).

#include <filesystem>
#include <opencv2/core.hpp>

#include "slamcast/dataset/image.h"

namespace slamcast::dataset::detail {

cv::Mat decode_image(const std::filesystem::path& file, int flags);
// A CV_16UC1 matrix, or kInvalidArgument for 8-bit / multi-channel images.
cv::Mat decode_depth(const std::filesystem::path& file);
void decode_color_into(const std::filesystem::path& file, ColorImage& out);

}  // namespace slamcast::dataset::detail
