#pragma once
// Image files (slamcast::dataset, decoded and encoded with OpenCV).
// Errors: kNotFound for a missing file, kInvalidArgument (with the file name) for
// one that does not decode or has the wrong pixel format.

#include <filesystem>

#include "slamcast/dataset/image.h"

namespace slamcast::dataset {

// A 16-bit single-channel PNG (8-bit or multi-channel depth is refused).
RawDepthImage read_depth_image(const std::filesystem::path& file);
// Any colour image OpenCV reads (JPEG, PNG, ...), as RGB8.
ColorImage read_color_image(const std::filesystem::path& file);

// PNG; `compression` 0-9 (zlib level; 1 is fast and still lossless).
void write_depth_png(const std::filesystem::path& file, const RawDepthImage& depth, int compression = 1);
void write_color_png(const std::filesystem::path& file, const ColorImage& color, int compression = 1);

}  // namespace slamcast::dataset
