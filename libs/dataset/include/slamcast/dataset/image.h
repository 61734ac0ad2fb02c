#pragma once
// Owning row-major images with tightly packed rows. Frames hand them to fusion
// as they are: depth in metres (float, 0 = invalid) and RGB8 colour.

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "slamcast/core/error.h"
#include "slamcast/core/voxel.h"

namespace slamcast::dataset {

template <class T>
class Image {
 public:
  using Pixel = T;

  Image() = default;
  Image(int width, int height, T fill = T{}) { resize(width, height, fill); }

  int width() const { return width_; }
  int height() const { return height_; }
  size_t pixel_count() const { return pixels_.size(); }
  bool empty() const { return pixels_.empty(); }

  T* data() { return pixels_.data(); }
  const T* data() const { return pixels_.data(); }
  T* row(int y) { return pixels_.data() + static_cast<size_t>(y) * static_cast<size_t>(width_); }
  const T* row(int y) const { return pixels_.data() + static_cast<size_t>(y) * static_cast<size_t>(width_); }
  T& operator()(int x, int y) { return row(y)[x]; }
  const T& operator()(int x, int y) const { return row(y)[x]; }
  std::span<T> pixels() { return pixels_; }
  std::span<const T> pixels() const { return pixels_; }

  // Sets the size and every pixel to `fill`; the allocation is kept when it is
  // large enough, so frame buffers can be reused from frame to frame.
  void resize(int width, int height, T fill = T{}) {
    set_size(width, height);
    pixels_.assign(static_cast<size_t>(width) * static_cast<size_t>(height), fill);
  }

  // Sets the size for a caller that writes every pixel next: pixels the buffer held already
  // keep their old values, new ones are T{} (no pass over the whole image first).
  void resize_for_overwrite(int width, int height) {
    set_size(width, height);
    pixels_.resize(static_cast<size_t>(width) * static_cast<size_t>(height));
  }

  friend bool operator==(const Image& a, const Image& b) {
    return a.width_ == b.width_ && a.height_ == b.height_ && a.pixels_ == b.pixels_;
  }

 private:
  void set_size(int width, int height) {
    if (width < 0 || height < 0) {
      throw_error(ErrorCode::kInvalidArgument,
                  "image size " + std::to_string(width) + "x" + std::to_string(height) + " is negative");
    }
    width_ = width;
    height_ = height;
  }

  int width_ = 0;
  int height_ = 0;
  std::vector<T> pixels_;
};

using DepthImage = Image<float>;       // metres, 0 = invalid
using RawDepthImage = Image<uint16_t>;  // sensor units (see DepthConversion)
using ColorImage = Image<Rgb8>;

}  // namespace slamcast::dataset
