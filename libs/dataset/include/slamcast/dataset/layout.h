#pragma once
// Dataset layouts on disk and their index: which files make up each frame, the
// timestamps, ground-truth poses, intrinsics and depth conversion. Indexing reads
// only text files, so it needs no image decoder; dataset.h decodes the frames.
//
// Layouts:
//  * TUM RGB-D: rgb.txt + depth.txt ("timestamp file" lines, associated like
//    associate.py) or associations.txt, optional groundtruth.txt
//    ("timestamp tx ty tz qx qy qz qw"), depth scale 5000, 0 invalid.
//  * ICL-NUIM (TUM-compatible release): the TUM layout, usually associations.txt and a
//    *.gt.freiburg trajectory, intrinsics fx 481.20, fy -480.00, cx 319.5, cy 239.5.
//  * 7-Scenes / 3DMatch: frame-NNNNNN.depth.png, frame-NNNNNN.color.{jpg,png},
//    frame-NNNNNN.pose.txt (4x4 camera-to-world) and camera-intrinsics.txt (3x3 K),
//    depth scale 1000, 0 and 65535 invalid, 30 Hz.
//
// Intrinsics, first match wins: DatasetOptions::intrinsics; intrinsics.txt or
// calibration.txt in the folder (read_intrinsics_file); camera-intrinsics.txt
// (7-Scenes); DatasetOptions::tum_camera; for TUM-like folders the name
// (rgbd_dataset_freiburgN -> fr N; "living_room", "icl", "_frei_png" or a
// *.gt.freiburg file -> ICL-NUIM); else the TUM default (525, 525, 319.5, 239.5).

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "slamcast/core/camera.h"
#include "slamcast/core/math.h"
#include "slamcast/dataset/frame.h"

namespace slamcast::dataset {

enum class DatasetLayout { kAuto, kTum, kIclNuim, kSevenScenes };
std::string_view to_string(DatasetLayout layout);

// Published intrinsics of the TUM RGB-D Kinects and of ICL-NUIM (640x480).
enum class TumCamera { kAuto, kDefault, kFreiburg1, kFreiburg2, kFreiburg3, kIclNuim };
Intrinsics tum_camera_intrinsics(TumCamera camera);

inline constexpr size_t kAllFrames = std::numeric_limits<size_t>::max();

struct DatasetOptions {
  DatasetLayout layout = DatasetLayout::kAuto;
  std::optional<Intrinsics> intrinsics;  // overrides files and defaults
  TumCamera tum_camera = TumCamera::kAuto;

  // Depth conversion; unset fields take the layout's defaults.
  std::optional<float> depth_scale;
  std::optional<std::vector<uint16_t>> invalid_depth_values;
  float min_depth = 0.0f;
  float max_depth = std::numeric_limits<float>::infinity();

  // Slice of the sequence: frames first, first + stride, ... (at most count).
  size_t first = 0;
  size_t stride = 1;
  size_t count = kAllFrames;

  double max_time_difference = 0.02;  // seconds, colour/depth/ground-truth association
  bool load_color = true;
};

struct FrameEntry {
  int64_t index = 0;      // frame number in the whole sequence
  double timestamp = 0.0;
  std::filesystem::path depth;
  std::filesystem::path color;  // empty: no colour
  std::optional<Pose> ground_truth;
};

struct DatasetIndex {
  std::filesystem::path root;
  DatasetLayout layout = DatasetLayout::kTum;
  Intrinsics intrinsics;  // width/height 0 when only the images tell (4-number intrinsics files)
  DepthConversion depth_conversion;
  std::vector<FrameEntry> frames;  // the slice
  size_t sequence_length = 0;      // frames in the whole sequence
  std::string intrinsics_source;   // where the intrinsics came from, for logs
};

// Which layout `root` holds. Throws kNotFound when it is not a directory and
// kInvalidArgument when no layout is recognised.
DatasetLayout detect_layout(const std::filesystem::path& root);

// Reads the text files of the dataset at `root` and lists the frames of the
// requested slice. Checks that their image files exist (kNotFound with the file
// name); malformed text files give kInvalidArgument with file and line; a slice
// that starts past the end gives kOutOfRange.
DatasetIndex index_dataset(const std::filesystem::path& root, const DatasetOptions& options = {});

// --- Text formats -----------------------------------------------------------

struct TimedFile {
  double timestamp = 0.0;
  std::string file;  // relative to the dataset root
};
// rgb.txt / depth.txt: "timestamp file" lines, '#' comments.
std::vector<TimedFile> read_tum_file_list(const std::filesystem::path& file);

// Intrinsics files (intrinsics.txt / calibration.txt): whitespace-separated
// numbers, '#' comments, one of
//   "width height fx fy cx cy"  (what write_intrinsics_file writes)
//   "fx fy cx cy"               (size from the images: width = height = 0)
//   a 3x3 matrix K              (camera-intrinsics.txt, size from the images)
Intrinsics read_intrinsics_file(const std::filesystem::path& file);
void write_intrinsics_file(const std::filesystem::path& file, const Intrinsics& intrinsics);

// A 4x4 row-major matrix (7-Scenes pose files); the last row must be 0 0 0 1.
Pose read_pose_matrix_file(const std::filesystem::path& file);

}  // namespace slamcast::dataset
