#include "slamcast/dataset/tum_writer.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <string>

#include "slamcast/dataset/image_io.h"
#include "slamcast/dataset/layout.h"
#include "text_file.h"

namespace fs = std::filesystem;

namespace slamcast::dataset {
namespace {

std::string timestamp_name(double t) {
  char name[64];
  std::snprintf(name, sizeof name, "%.6f", t);
  return name;
}

void write_list(const fs::path& file, const char* what, const std::vector<std::string>& lines) {
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  out << "# " << what << "\n# timestamp filename\n";
  for (const auto& l : lines) out << l << '\n';
  if (!out) throw_error(ErrorCode::kInvalidArgument, "cannot write " + detail::quoted(file));
}

}  // namespace

TumWriter::TumWriter(const fs::path& root, const Intrinsics& intrinsics, float depth_scale)
    : root_(root), intrinsics_(intrinsics) {
  if (!intrinsics.valid()) throw_error(ErrorCode::kInvalidArgument, "TUM writer: intrinsics are not valid");
  conversion_.scale = depth_scale;
  conversion_.validate();
  std::error_code ec;
  if (fs::exists(root / "depth.txt", ec)) {
    throw_error(ErrorCode::kAlreadyExists, "a dataset already exists in " + detail::quoted(root));
  }
  fs::create_directories(root / "rgb", ec);
  if (!ec) fs::create_directories(root / "depth", ec);
  if (ec) throw_error(ErrorCode::kInvalidArgument, "cannot create " + detail::quoted(root) + ": " + ec.message());
}

TumWriter::~TumWriter() {
  if (finished_) return;
  try {
    finish();
  } catch (...) {  // a destructor must not throw; finish() reports errors to callers that call it
  }
}

void TumWriter::write(const Frame& frame) {
  if (finished_) throw_error(ErrorCode::kFailedPrecondition, "TUM writer: write() after finish()");
  if (!(frame.intrinsics == intrinsics_) || frame.depth.width() != intrinsics_.width ||
      frame.depth.height() != intrinsics_.height) {
    throw_error(ErrorCode::kInvalidArgument, "TUM writer: frame " + std::to_string(frame.index) +
                                                 " has other intrinsics or size than the sequence");
  }
  if (frame.has_color() && (frame.color.width() != frame.depth.width() || frame.color.height() != frame.depth.height())) {
    throw_error(ErrorCode::kInvalidArgument, "TUM writer: colour and depth of frame " + std::to_string(frame.index) +
                                                 " differ in size");
  }
  const std::string name = timestamp_name(frame.timestamp) + ".png";
  {
    std::lock_guard lock(mutex_);
    const bool duplicate = std::any_of(entries_.begin(), entries_.end(), [&](const Entry& e) {
      return timestamp_name(e.timestamp) == timestamp_name(frame.timestamp);
    });
    if (duplicate) {
      throw_error(ErrorCode::kInvalidArgument, "TUM writer: two frames at timestamp " + timestamp_name(frame.timestamp));
    }
    entries_.push_back({frame.timestamp, frame.has_color(), frame.ground_truth});
  }
  write_depth_png(root_ / "depth" / name, conversion_.to_raw(frame.depth));
  if (frame.has_color()) write_color_png(root_ / "rgb" / name, frame.color);
}

void TumWriter::finish() {
  std::lock_guard lock(mutex_);
  if (finished_) return;
  finished_ = true;
  std::sort(entries_.begin(), entries_.end(), [](const Entry& a, const Entry& b) { return a.timestamp < b.timestamp; });
  std::vector<std::string> depth_lines, rgb_lines;
  std::vector<TimedPose> poses;
  for (const Entry& e : entries_) {
    const std::string t = timestamp_name(e.timestamp);
    depth_lines.push_back(t + " depth/" + t + ".png");
    if (e.has_color) rgb_lines.push_back(t + " rgb/" + t + ".png");
    if (e.pose) poses.push_back({e.timestamp, *e.pose});
  }
  write_intrinsics_file(root_ / "intrinsics.txt", intrinsics_);
  if (!rgb_lines.empty()) write_list(root_ / "rgb.txt", "color images", rgb_lines);
  if (!poses.empty()) write_tum_trajectory(root_ / "groundtruth.txt", poses);
  write_list(root_ / "depth.txt", "depth maps", depth_lines);  // last: its presence marks a complete dataset
}

void write_tum_dataset(const fs::path& root, const FrameSource& source, float depth_scale, ThreadPool& pool) {
  TumWriter writer(root, source.intrinsics(), depth_scale);
  pool.parallel_for(0, source.size(), 1, [&](size_t begin, size_t end) {
    Frame frame;
    for (size_t i = begin; i < end; ++i) {
      source.read_into(i, frame);
      writer.write(frame);
    }
  });
  writer.finish();
}

void write_synthetic_sequence(const fs::path& root, const SyntheticSequence& sequence,
                              const SyntheticWriteOptions& options, ThreadPool& pool) {
  write_tum_dataset(root, sequence, options.depth_scale, pool);
  if (options.surface_spacing > 0) write_ply(root / "surface.ply", sequence.scene().sample_surface(options.surface_spacing));
}

}  // namespace slamcast::dataset
