#include "slamcast/dataset/layout.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <regex>
#include <string>

#include "slamcast/core/error.h"
#include "slamcast/dataset/association.h"
#include "slamcast/dataset/trajectory.h"
#include "text_file.h"

namespace fs = std::filesystem;

namespace slamcast::dataset {
namespace {

using detail::quoted;

constexpr double kSevenScenesRate = 30.0;  // Hz

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

// The folder's own name (also for "a/b/" and ".").
std::string folder_name(const fs::path& root) {
  std::error_code ec;
  fs::path p = fs::weakly_canonical(root, ec);
  if (ec) p = root.lexically_normal();
  if (p.filename().empty()) p = p.parent_path();
  return lower(p.filename().string());
}

bool is_file(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}

// frame numbers of frame-NNNNNN.depth.png files, sorted.
std::vector<int64_t> seven_scenes_frame_numbers(const fs::path& root) {
  static const std::regex pattern(R"(frame-(\d+)\.depth\.png)");
  std::vector<int64_t> numbers;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(root, ec)) {
    const std::string name = entry.path().filename().string();
    std::smatch m;
    if (std::regex_match(name, m, pattern)) numbers.push_back(std::stoll(m[1].str()));
  }
  std::sort(numbers.begin(), numbers.end());
  return numbers;
}

std::vector<fs::path> files_with_suffix(const fs::path& root, const std::string& suffix) {
  std::vector<fs::path> files;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(root, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.size() > suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0) {
      files.push_back(entry.path());
    }
  }
  std::sort(files.begin(), files.end());
  return files;
}

bool looks_like_icl_nuim(const fs::path& root) {
  const std::string name = folder_name(root);
  for (const char* hint : {"living_room", "livingroom", "icl", "_frei_png"}) {
    if (name.find(hint) != std::string::npos) return true;
  }
  return !files_with_suffix(root, ".gt.freiburg").empty();
}

TumCamera tum_camera_from_name(const fs::path& root) {
  static const std::regex pattern(R"(freiburg([123]))");
  const std::string name = folder_name(root);
  std::smatch m;
  if (std::regex_search(name, m, pattern)) {
    switch (m[1].str()[0]) {
      case '1': return TumCamera::kFreiburg1;
      case '2': return TumCamera::kFreiburg2;
      default: return TumCamera::kFreiburg3;
    }
  }
  return TumCamera::kDefault;
}

// nullopt for a pose of non-finite values (a tracking failure in 7-Scenes/3DMatch).
std::optional<Pose> parse_pose_matrix(const fs::path& file) {
  const std::string text = detail::read_text_file(file);
  std::vector<double> v;
  detail::for_each_line(text, [&](const std::vector<std::string_view>& tokens, size_t line) {
    for (auto t : tokens) v.push_back(detail::parse_double(t, file, line));
  });
  if (v.size() != 16) {
    throw_error(ErrorCode::kInvalidArgument,
                quoted(file) + ": expected a 4x4 matrix (16 numbers), got " + std::to_string(v.size()));
  }
  if (!std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); })) return std::nullopt;
  if (std::abs(v[12]) > 1e-6 || std::abs(v[13]) > 1e-6 || std::abs(v[14]) > 1e-6 || std::abs(v[15] - 1) > 1e-6) {
    throw_error(ErrorCode::kInvalidArgument, quoted(file) + ": the last row of a pose must be 0 0 0 1");
  }
  return Pose::from_matrix4(v.data());
}

void require_exists(const fs::path& file) {
  if (!is_file(file)) throw_error(ErrorCode::kNotFound, "missing file " + quoted(file));
}

struct SequenceFrame {
  double timestamp = 0.0;
  fs::path depth;
  fs::path color;
};

// The TUM / ICL-NUIM frame list: depth frames paired with colour frames.
std::vector<SequenceFrame> tum_sequence(const fs::path& root, double max_difference) {
  std::vector<SequenceFrame> frames;
  const fs::path depth_list = root / "depth.txt";
  const fs::path rgb_list = root / "rgb.txt";
  const fs::path associations = root / "associations.txt";
  if (is_file(depth_list)) {
    const auto depth = read_tum_file_list(depth_list);
    if (!is_file(rgb_list)) {
      for (const auto& d : depth) frames.push_back({d.timestamp, root / d.file, {}});
      return frames;
    }
    const auto rgb = read_tum_file_list(rgb_list);
    std::vector<double> dt(depth.size()), ct(rgb.size());
    for (size_t i = 0; i < depth.size(); ++i) dt[i] = depth[i].timestamp;
    for (size_t i = 0; i < rgb.size(); ++i) ct[i] = rgb[i].timestamp;
    for (const auto& m : associate_timestamps(dt, ct, max_difference)) {
      frames.push_back({depth[m.first].timestamp, root / depth[m.first].file, root / rgb[m.second].file});
    }
    return frames;
  }
  // associations.txt: "t1 file1 t2 file2"; the depth file is the one under depth/
  // (associate.py writes rgb first, ICL-NUIM depth first).
  const std::string text = detail::read_text_file(associations);
  detail::for_each_line(text, [&](const std::vector<std::string_view>& tokens, size_t line) {
    if (tokens.size() != 4) detail::throw_parse_error(associations, line, "expected 't1 file1 t2 file2'");
    const double t1 = detail::parse_double(tokens[0], associations, line);
    const double t2 = detail::parse_double(tokens[2], associations, line);
    const std::string f1(tokens[1]), f2(tokens[3]);
    const bool first_is_depth = lower(f1).find("depth") != std::string::npos && lower(f2).find("depth") == std::string::npos;
    if (first_is_depth) {
      frames.push_back({t1, root / f1, root / f2});
    } else {
      frames.push_back({t2, root / f2, root / f1});
    }
  });
  return frames;
}

std::vector<TimedPose> tum_ground_truth(const fs::path& root) {
  if (is_file(root / "groundtruth.txt")) return read_tum_trajectory(root / "groundtruth.txt");
  const auto freiburg = files_with_suffix(root, ".gt.freiburg");
  if (freiburg.size() > 1) {
    throw_error(ErrorCode::kInvalidArgument, quoted(root) + " holds several *.gt.freiburg trajectories; keep one");
  }
  if (freiburg.size() == 1) return read_tum_trajectory(freiburg.front());
  return {};
}

struct ResolvedIntrinsics {
  Intrinsics intrinsics;
  std::string source;
};

ResolvedIntrinsics resolve_intrinsics(const fs::path& root, DatasetLayout layout, const DatasetOptions& options) {
  if (options.intrinsics) {
    if (!options.intrinsics->valid()) throw_error(ErrorCode::kInvalidArgument, "the given intrinsics are not valid");
    return {*options.intrinsics, "options"};
  }
  for (const char* name : {"intrinsics.txt", "calibration.txt", "camera-intrinsics.txt"}) {
    if (is_file(root / name)) return {read_intrinsics_file(root / name), (root / name).string()};
  }
  TumCamera camera = options.tum_camera;
  if (camera == TumCamera::kAuto) {
    if (layout == DatasetLayout::kSevenScenes) return {Intrinsics{640, 480, 585.0f, 585.0f, 320.0f, 240.0f}, "7-Scenes default"};
    camera = layout == DatasetLayout::kIclNuim ? TumCamera::kIclNuim : tum_camera_from_name(root);
  }
  static const char* names[] = {"auto", "TUM default", "TUM freiburg1", "TUM freiburg2", "TUM freiburg3", "ICL-NUIM"};
  return {tum_camera_intrinsics(camera), names[static_cast<int>(camera)]};
}

DepthConversion resolve_conversion(DatasetLayout layout, const DatasetOptions& options) {
  DepthConversion c;
  c.scale = layout == DatasetLayout::kSevenScenes ? 1000.0f : 5000.0f;
  c.invalid_values = layout == DatasetLayout::kSevenScenes ? std::vector<uint16_t>{0, 65535} : std::vector<uint16_t>{0};
  if (options.depth_scale) c.scale = *options.depth_scale;
  if (options.invalid_depth_values) c.invalid_values = *options.invalid_depth_values;
  c.min_depth = options.min_depth;
  c.max_depth = options.max_depth;
  c.validate();
  return c;
}

// Positions of the slice within a sequence of `total` frames.
std::vector<size_t> slice_positions(size_t total, const DatasetOptions& options, const fs::path& root) {
  if (options.stride == 0) throw_error(ErrorCode::kInvalidArgument, "frame stride must be at least 1");
  if (options.count == 0) throw_error(ErrorCode::kInvalidArgument, "frame count must be at least 1");
  if (total == 0) throw_error(ErrorCode::kInvalidArgument, quoted(root) + " lists no frames");
  if (options.first >= total) {
    throw_error(ErrorCode::kOutOfRange, "first frame " + std::to_string(options.first) + " is past the end of the " +
                                            std::to_string(total) + " frames of " + quoted(root));
  }
  std::vector<size_t> positions;
  for (size_t i = options.first; i < total && positions.size() < options.count; i += options.stride) {
    positions.push_back(i);
    if (total - i <= options.stride) break;  // the next step would overflow or pass the end
  }
  return positions;
}

}  // namespace

std::string_view to_string(DatasetLayout layout) {
  switch (layout) {
    case DatasetLayout::kAuto: return "auto";
    case DatasetLayout::kTum: return "TUM RGB-D";
    case DatasetLayout::kIclNuim: return "ICL-NUIM";
    case DatasetLayout::kSevenScenes: return "7-Scenes";
  }
  return "unknown";
}

Intrinsics tum_camera_intrinsics(TumCamera camera) {
  switch (camera) {
    case TumCamera::kFreiburg1: return {640, 480, 517.3f, 516.5f, 318.6f, 255.3f};
    case TumCamera::kFreiburg2: return {640, 480, 520.9f, 521.0f, 325.1f, 249.7f};
    case TumCamera::kFreiburg3: return {640, 480, 535.4f, 539.2f, 320.1f, 247.6f};
    case TumCamera::kIclNuim: return {640, 480, 481.20f, -480.00f, 319.5f, 239.5f};
    case TumCamera::kAuto:
    case TumCamera::kDefault: break;
  }
  return {640, 480, 525.0f, 525.0f, 319.5f, 239.5f};
}

DatasetLayout detect_layout(const fs::path& root) {
  std::error_code ec;
  if (!fs::is_directory(root, ec)) throw_error(ErrorCode::kNotFound, "dataset folder " + quoted(root) + " does not exist");
  if (is_file(root / "frame-000000.depth.png") || !seven_scenes_frame_numbers(root).empty()) {
    return DatasetLayout::kSevenScenes;
  }
  if (is_file(root / "depth.txt") || is_file(root / "associations.txt")) {
    return looks_like_icl_nuim(root) ? DatasetLayout::kIclNuim : DatasetLayout::kTum;
  }
  throw_error(ErrorCode::kInvalidArgument,
              "no dataset layout recognised in " + quoted(root) +
                  ": expected depth.txt or associations.txt (TUM RGB-D, ICL-NUIM) or frame-NNNNNN.depth.png (7-Scenes)");
}

DatasetIndex index_dataset(const fs::path& root, const DatasetOptions& options) {
  DatasetIndex index;
  index.root = root;
  const DatasetLayout detected = detect_layout(root);
  index.layout = options.layout == DatasetLayout::kAuto ? detected : options.layout;
  if ((index.layout == DatasetLayout::kSevenScenes) != (detected == DatasetLayout::kSevenScenes)) {
    throw_error(ErrorCode::kInvalidArgument, quoted(root) + " holds a " + std::string(to_string(detected)) +
                                                 " layout, not " + std::string(to_string(index.layout)));
  }
  auto resolved = resolve_intrinsics(root, index.layout, options);
  index.intrinsics = resolved.intrinsics;
  index.intrinsics_source = resolved.source;
  index.depth_conversion = resolve_conversion(index.layout, options);

  if (index.layout == DatasetLayout::kSevenScenes) {
    const auto numbers = seven_scenes_frame_numbers(root);
    index.sequence_length = numbers.size();
    const auto positions = slice_positions(numbers.size(), options, root);
    auto frame_file = [&](int64_t n, const char* suffix) {
      char name[64];
      std::snprintf(name, sizeof name, "frame-%06lld.%s", static_cast<long long>(n), suffix);
      return root / name;
    };
    // Colour and poses are there for every frame or for none (decided by the first).
    const int64_t n0 = numbers[positions.front()];
    const char* color_suffix = is_file(frame_file(n0, "color.jpg"))   ? "color.jpg"
                               : is_file(frame_file(n0, "color.png")) ? "color.png"
                                                                      : nullptr;
    const bool has_poses = is_file(frame_file(n0, "pose.txt"));
    for (size_t pos : positions) {
      const int64_t n = numbers[pos];
      FrameEntry e;
      e.index = n;
      e.timestamp = static_cast<double>(n) / kSevenScenesRate;
      e.depth = frame_file(n, "depth.png");
      if (color_suffix && options.load_color) {
        e.color = frame_file(n, color_suffix);
        require_exists(e.color);
      }
      if (has_poses) e.ground_truth = parse_pose_matrix(frame_file(n, "pose.txt"));
      index.frames.push_back(std::move(e));
    }
    return index;
  }

  const auto sequence = tum_sequence(root, options.max_time_difference);
  index.sequence_length = sequence.size();
  const auto positions = slice_positions(sequence.size(), options, root);
  const auto truth = tum_ground_truth(root);
  std::vector<double> frame_times, truth_times(truth.size());
  for (size_t pos : positions) frame_times.push_back(sequence[pos].timestamp);
  for (size_t i = 0; i < truth.size(); ++i) truth_times[i] = truth[i].timestamp;
  std::vector<std::optional<Pose>> poses(positions.size());
  for (const auto& m : associate_timestamps(frame_times, truth_times, options.max_time_difference)) {
    poses[m.first] = truth[m.second].pose;
  }
  for (size_t k = 0; k < positions.size(); ++k) {
    const SequenceFrame& s = sequence[positions[k]];
    FrameEntry e;
    e.index = static_cast<int64_t>(positions[k]);
    e.timestamp = s.timestamp;
    e.depth = s.depth;
    require_exists(e.depth);
    if (options.load_color && !s.color.empty()) {
      e.color = s.color;
      require_exists(e.color);
    }
    e.ground_truth = poses[k];
    index.frames.push_back(std::move(e));
  }
  return index;
}

std::vector<TimedFile> read_tum_file_list(const fs::path& file) {
  const std::string text = detail::read_text_file(file);
  std::vector<TimedFile> list;
  detail::for_each_line(text, [&](const std::vector<std::string_view>& tokens, size_t line) {
    if (tokens.size() != 2) {
      detail::throw_parse_error(file, line, "expected 'timestamp file', got " + std::to_string(tokens.size()) + " fields");
    }
    list.push_back({detail::parse_double(tokens[0], file, line), std::string(tokens[1])});
  });
  return list;
}

Intrinsics read_intrinsics_file(const fs::path& file) {
  const std::string text = detail::read_text_file(file);
  std::vector<double> v;
  detail::for_each_line(text, [&](const std::vector<std::string_view>& tokens, size_t line) {
    for (auto t : tokens) v.push_back(detail::parse_double(t, file, line));
  });
  Intrinsics k;
  if (v.size() == 6) {
    if (v[0] != std::floor(v[0]) || v[1] != std::floor(v[1]) || v[0] < 1 || v[1] < 1 || v[0] > 1e5 || v[1] > 1e5) {
      throw_error(ErrorCode::kInvalidArgument, quoted(file) + ": image size must be two positive integers");
    }
    k = {static_cast<int32_t>(v[0]), static_cast<int32_t>(v[1]), static_cast<float>(v[2]), static_cast<float>(v[3]),
         static_cast<float>(v[4]), static_cast<float>(v[5])};
  } else if (v.size() == 4) {
    k = {0, 0, static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2]), static_cast<float>(v[3])};
  } else if (v.size() == 9) {
    if (v[1] != 0 || v[3] != 0 || v[6] != 0 || v[7] != 0 || v[8] != 1) {
      throw_error(ErrorCode::kInvalidArgument, quoted(file) + ": a 3x3 K must be [fx 0 cx; 0 fy cy; 0 0 1]");
    }
    k = {0, 0, static_cast<float>(v[0]), static_cast<float>(v[4]), static_cast<float>(v[2]), static_cast<float>(v[5])};
  } else {
    throw_error(ErrorCode::kInvalidArgument, quoted(file) + ": expected 'width height fx fy cx cy', 'fx fy cx cy' or a "
                                                            "3x3 matrix, got " + std::to_string(v.size()) + " numbers");
  }
  if (k.fx == 0 || k.fy == 0 || !std::isfinite(k.fx) || !std::isfinite(k.fy) || !std::isfinite(k.cx) ||
      !std::isfinite(k.cy)) {
    throw_error(ErrorCode::kInvalidArgument, quoted(file) + ": focal lengths must be finite and non-zero");
  }
  return k;
}

void write_intrinsics_file(const fs::path& file, const Intrinsics& k) {
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  char line[256];
  std::snprintf(line, sizeof line, "# width height fx fy cx cy\n%d %d %.9g %.9g %.9g %.9g\n", k.width, k.height, k.fx,
                k.fy, k.cx, k.cy);
  out << line;
  if (!out) throw_error(ErrorCode::kInvalidArgument, "cannot write " + quoted(file));
}

Pose read_pose_matrix_file(const fs::path& file) {
  const auto pose = parse_pose_matrix(file);
  if (!pose) throw_error(ErrorCode::kInvalidArgument, quoted(file) + ": the pose has non-finite values");
  return *pose;
}

}  // namespace slamcast::dataset
