#include "slamcast/dataset/image_io.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "image_decode.h"
#include "text_file.h"

namespace fs = std::filesystem;

namespace slamcast::dataset {
namespace detail {

cv::Mat decode_image(const fs::path& file, int flags) {
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) throw_error(ErrorCode::kNotFound, "missing image " + quoted(file));
  cv::Mat image;
  try {
    image = cv::imread(file.string(), flags);
  } catch (const cv::Exception& e) {
    throw_error(ErrorCode::kInvalidArgument, "cannot decode image " + quoted(file) + ": " + e.what());
  }
  if (image.empty()) throw_error(ErrorCode::kInvalidArgument, "cannot decode image " + quoted(file));
  return image;
}

cv::Mat decode_depth(const fs::path& file) {
  cv::Mat m = decode_image(file, cv::IMREAD_UNCHANGED);
  if (m.channels() != 1) {
    throw_error(ErrorCode::kInvalidArgument, "depth image " + quoted(file) + " has " + std::to_string(m.channels()) +
                                                 " channels, expected a single-channel 16-bit image");
  }
  if (m.depth() != CV_16U) {
    const char* what = m.depth() == CV_8U ? "8-bit" : "not 16-bit unsigned";
    throw_error(ErrorCode::kInvalidArgument,
                "depth image " + quoted(file) + " is " + what + ", expected a 16-bit image");
  }
  return m;
}

void decode_color_into(const fs::path& file, ColorImage& out) {
  const cv::Mat bgr = decode_image(file, cv::IMREAD_COLOR);
  out.resize(bgr.cols, bgr.rows);
  cv::Mat rgb(bgr.rows, bgr.cols, CV_8UC3, out.data());
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
}

}  // namespace detail

RawDepthImage read_depth_image(const fs::path& file) {
  const cv::Mat m = detail::decode_depth(file);
  RawDepthImage out(m.cols, m.rows);
  for (int y = 0; y < m.rows; ++y) {
    const auto* src = m.ptr<uint16_t>(y);
    std::copy(src, src + m.cols, out.row(y));
  }
  return out;
}

ColorImage read_color_image(const fs::path& file) {
  ColorImage out;
  detail::decode_color_into(file, out);
  return out;
}

namespace {

void write_png(const fs::path& file, const cv::Mat& image, int compression) {
  if (compression < 0 || compression > 9) {
    throw_error(ErrorCode::kInvalidArgument, "PNG compression level must be 0-9, got " + std::to_string(compression));
  }
  bool ok = false;
  try {
    ok = cv::imwrite(file.string(), image, {cv::IMWRITE_PNG_COMPRESSION, compression});
  } catch (const cv::Exception& e) {
    throw_error(ErrorCode::kInvalidArgument, "cannot write " + detail::quoted(file) + ": " + e.what());
  }
  if (!ok) throw_error(ErrorCode::kInvalidArgument, "cannot write " + detail::quoted(file));
}

}  // namespace

void write_depth_png(const fs::path& file, const RawDepthImage& depth, int compression) {
  if (depth.empty()) throw_error(ErrorCode::kInvalidArgument, "cannot write an empty depth image to " + detail::quoted(file));
  const cv::Mat m(depth.height(), depth.width(), CV_16UC1, const_cast<uint16_t*>(depth.data()));
  write_png(file, m, compression);
}

void write_color_png(const fs::path& file, const ColorImage& color, int compression) {
  if (color.empty()) throw_error(ErrorCode::kInvalidArgument, "cannot write an empty colour image to " + detail::quoted(file));
  const cv::Mat rgb(color.height(), color.width(), CV_8UC3, const_cast<Rgb8*>(color.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  write_png(file, bgr, compression);
}

}  // namespace slamcast::dataset
