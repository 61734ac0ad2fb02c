#include "slamcast/dataset/trajectory.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>

#include "slamcast/core/error.h"
#include "slamcast/dataset/association.h"
#include "text_file.h"

namespace slamcast::dataset {
namespace {

Eigen::Matrix3d to_eigen(const Mat3f& m) {
  Eigen::Matrix3d e;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) e(r, c) = m(r, c);
  return e;
}

Mat3f from_eigen(const Eigen::Matrix3d& e) {
  Mat3f m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = static_cast<float>(e(r, c));
  return m;
}

Eigen::Vector3d to_eigen(const Vec3f& v) { return {v.x, v.y, v.z}; }

void require_same_length(size_t a, size_t b, const char* what) {
  if (a != b) {
    throw_error(ErrorCode::kInvalidArgument, std::string(what) + ": estimate has " + std::to_string(a) +
                                                 " poses, reference " + std::to_string(b));
  }
}

}  // namespace

Mat3f rotation_from_quaternion(double qx, double qy, double qz, double qw) {
  const double n = std::sqrt(qx * qx + qy * qy + qz * qz + qw * qw);
  if (!(n > 1e-12) || !std::isfinite(n)) {
    throw_error(ErrorCode::kInvalidArgument, "quaternion (" + std::to_string(qx) + ", " + std::to_string(qy) + ", " +
                                                 std::to_string(qz) + ", " + std::to_string(qw) +
                                                 ") has no rotation");
  }
  return from_eigen(Eigen::Quaterniond(qw / n, qx / n, qy / n, qz / n).toRotationMatrix());
}

std::array<double, 4> quaternion_from_rotation(const Mat3f& rotation) {
  Eigen::Quaterniond q(to_eigen(rotation));
  q.normalize();
  if (q.w() < 0) q.coeffs() = -q.coeffs();
  return {q.x(), q.y(), q.z(), q.w()};
}

std::vector<TimedPose> read_tum_trajectory(const std::filesystem::path& file) {
  const std::string text = detail::read_text_file(file);
  std::vector<TimedPose> poses;
  detail::for_each_line(text, [&](const std::vector<std::string_view>& tokens, size_t line) {
    if (tokens.size() != 8) {
      detail::throw_parse_error(file, line, "expected 'timestamp tx ty tz qx qy qz qw', got " +
                                                std::to_string(tokens.size()) + " fields");
    }
    double v[8];
    for (int i = 0; i < 8; ++i) v[i] = detail::parse_double(tokens[static_cast<size_t>(i)], file, line);
    TimedPose p;
    p.timestamp = v[0];
    p.pose.translation = {static_cast<float>(v[1]), static_cast<float>(v[2]), static_cast<float>(v[3])};
    try {
      p.pose.rotation = rotation_from_quaternion(v[4], v[5], v[6], v[7]);
    } catch (const Error& e) {
      detail::throw_parse_error(file, line, e.what());
    }
    poses.push_back(p);
  });
  return poses;
}

void write_tum_trajectory(const std::filesystem::path& file, std::span<const TimedPose> trajectory) {
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw_error(ErrorCode::kInvalidArgument, "cannot write " + detail::quoted(file));
  out << "# timestamp tx ty tz qx qy qz qw\n";
  char line[256];
  for (const TimedPose& p : trajectory) {
    const auto q = quaternion_from_rotation(p.pose.rotation);
    const Vec3f& t = p.pose.translation;
    std::snprintf(line, sizeof line, "%.6f %.7f %.7f %.7f %.9f %.9f %.9f %.9f\n", p.timestamp, t.x, t.y, t.z, q[0],
                  q[1], q[2], q[3]);
    out << line;
  }
  if (!out) throw_error(ErrorCode::kInvalidArgument, "cannot write " + detail::quoted(file));
}

TrajectoryPair match_trajectories(std::span<const TimedPose> estimate, std::span<const TimedPose> reference,
                                  double max_difference) {
  std::vector<double> a(estimate.size()), b(reference.size());
  for (size_t i = 0; i < a.size(); ++i) a[i] = estimate[i].timestamp;
  for (size_t i = 0; i < b.size(); ++i) b[i] = reference[i].timestamp;
  TrajectoryPair pair;
  for (const TimestampMatch& m : associate_timestamps(a, b, max_difference)) {
    pair.estimate.push_back(estimate[m.first].pose);
    pair.reference.push_back(reference[m.second].pose);
  }
  return pair;
}

Pose align_rigid(std::span<const Vec3f> source, std::span<const Vec3f> target) {
  require_same_length(source.size(), target.size(), "rigid alignment");
  if (source.size() < 3) {
    throw_error(ErrorCode::kInvalidArgument,
                "rigid alignment needs at least 3 positions, got " + std::to_string(source.size()));
  }
  Eigen::Matrix3Xd src(3, source.size()), dst(3, target.size());
  for (size_t i = 0; i < source.size(); ++i) {
    src.col(static_cast<Eigen::Index>(i)) = to_eigen(source[i]);
    dst.col(static_cast<Eigen::Index>(i)) = to_eigen(target[i]);
  }
  const Eigen::Matrix4d t = Eigen::umeyama(src, dst, /*with_scaling=*/false);
  Pose p;
  p.rotation = from_eigen(t.topLeftCorner<3, 3>());
  p.translation = {static_cast<float>(t(0, 3)), static_cast<float>(t(1, 3)), static_cast<float>(t(2, 3))};
  return p;
}

AbsoluteTrajectoryError absolute_trajectory_error(std::span<const Pose> estimate, std::span<const Pose> reference,
                                                  TrajectoryAlignment alignment) {
  require_same_length(estimate.size(), reference.size(), "absolute trajectory error");
  if (estimate.empty()) throw_error(ErrorCode::kInvalidArgument, "absolute trajectory error of an empty trajectory");
  AbsoluteTrajectoryError result;
  switch (alignment) {
    case TrajectoryAlignment::kNone: break;
    case TrajectoryAlignment::kFirstPose: result.alignment = reference.front() * estimate.front().inverse(); break;
    case TrajectoryAlignment::kRigid: {
      std::vector<Vec3f> src(estimate.size()), dst(reference.size());
      for (size_t i = 0; i < src.size(); ++i) {
        src[i] = estimate[i].translation;
        dst[i] = reference[i].translation;
      }
      result.alignment = align_rigid(src, dst);
      break;
    }
  }
  // Errors in double from the float poses: the alignment is applied in double too.
  const Eigen::Matrix3d r = to_eigen(result.alignment.rotation);
  const Eigen::Vector3d t = to_eigen(result.alignment.translation);
  std::vector<double> errors(estimate.size());
  double sum = 0.0, sum_sq = 0.0;
  for (size_t i = 0; i < estimate.size(); ++i) {
    const Eigen::Vector3d aligned = r * to_eigen(estimate[i].translation) + t;
    const double e = (aligned - to_eigen(reference[i].translation)).norm();
    errors[i] = e;
    sum += e;
    sum_sq += e * e;
    result.max = std::max(result.max, e);
  }
  const double n = static_cast<double>(errors.size());
  result.count = errors.size();
  result.mean = sum / n;
  result.rmse = std::sqrt(sum_sq / n);
  std::sort(errors.begin(), errors.end());
  result.median = errors.size() % 2 ? errors[errors.size() / 2]
                                    : 0.5 * (errors[errors.size() / 2 - 1] + errors[errors.size() / 2]);
  return result;
}

double rotation_angle(const Mat3f& rotation) {
  // atan2 of sine (the antisymmetric part, R - R^T = 2 sin(angle) [axis]x) and cosine (the trace):
  // acos of the trace alone resolves no small angle below sqrt(float epsilon), so a float rotation
  // product of two equal rotations would read as up to 0.03 degrees.
  const auto at = [&](int r, int c) { return static_cast<double>(rotation(r, c)); };
  const double sine = 0.5 * std::sqrt(std::pow(at(2, 1) - at(1, 2), 2) + std::pow(at(0, 2) - at(2, 0), 2) +
                                      std::pow(at(1, 0) - at(0, 1), 2));
  const double cosine = 0.5 * (at(0, 0) + at(1, 1) + at(2, 2) - 1.0);
  return std::atan2(sine, cosine);
}

RelativePoseError relative_pose_error(std::span<const Pose> estimate, std::span<const Pose> reference, size_t delta) {
  require_same_length(estimate.size(), reference.size(), "relative pose error");
  if (delta == 0 || delta >= estimate.size()) {
    throw_error(ErrorCode::kInvalidArgument, "relative pose error with delta " + std::to_string(delta) + " over " +
                                                 std::to_string(estimate.size()) + " poses");
  }
  // In double: the float Pose product would add noise comparable to small errors.
  auto to_iso = [](const Pose& p) {
    Eigen::Isometry3d e = Eigen::Isometry3d::Identity();
    e.linear() = to_eigen(p.rotation);
    e.translation() = to_eigen(p.translation);
    return e;
  };
  RelativePoseError result;
  double t_sum = 0, t_sq = 0, r_sum = 0, r_sq = 0;
  for (size_t i = 0; i + delta < estimate.size(); ++i) {
    const Eigen::Isometry3d est = to_iso(estimate[i]).inverse() * to_iso(estimate[i + delta]);
    const Eigen::Isometry3d ref = to_iso(reference[i]).inverse() * to_iso(reference[i + delta]);
    const Eigen::Isometry3d err = ref.inverse() * est;
    const double te = err.translation().norm();
    const double re = Eigen::AngleAxisd(err.linear()).angle();
    t_sum += te;
    t_sq += te * te;
    r_sum += re;
    r_sq += re * re;
    ++result.count;
  }
  const double n = static_cast<double>(result.count);
  result.translation_mean = t_sum / n;
  result.translation_rmse = std::sqrt(t_sq / n);
  result.rotation_mean = r_sum / n;
  result.rotation_rmse = std::sqrt(r_sq / n);
  return result;
}

}  // namespace slamcast::dataset
