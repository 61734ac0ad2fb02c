#pragma once
// Camera trajectories: TUM trajectory files, quaternions, and the accuracy
// metrics of the TUM RGB-D benchmark (absolute trajectory error, relative pose
// error) that the tracking tests use.

#include <array>
#include <cstddef>
#include <filesystem>
#include <span>
#include <vector>

#include "slamcast/core/math.h"

namespace slamcast::dataset {

struct TimedPose {
  double timestamp = 0.0;
  Pose pose;  // camera-to-world
};

// Rotation of the unit quaternion (x, y, z, w); the quaternion is normalised
// first. Throws kInvalidArgument for a zero or non-finite quaternion.
Mat3f rotation_from_quaternion(double qx, double qy, double qz, double qw);
// Unit quaternion (x, y, z, w) with w >= 0 of a rotation matrix.
std::array<double, 4> quaternion_from_rotation(const Mat3f& rotation);

// TUM trajectory file: one "timestamp tx ty tz qx qy qz qw" per line, '#' comments.
// Throws kNotFound when the file is missing and kInvalidArgument (with file and
// line) for a malformed line.
std::vector<TimedPose> read_tum_trajectory(const std::filesystem::path& file);
void write_tum_trajectory(const std::filesystem::path& file, std::span<const TimedPose> trajectory);

// Pairs of an estimated and a reference trajectory matched by timestamp
// (associate_timestamps), in the order of the estimate.
struct TrajectoryPair {
  std::vector<Pose> estimate;
  std::vector<Pose> reference;
};
TrajectoryPair match_trajectories(std::span<const TimedPose> estimate, std::span<const TimedPose> reference,
                                  double max_difference = 0.02);

enum class TrajectoryAlignment {
  kNone,       // compare as they are (both in the same world frame)
  kFirstPose,  // move the estimate so that its first pose equals the reference's
  kRigid,      // least-squares rotation + translation of the positions (Horn / Umeyama)
};

// The rigid transform T minimising sum |T * source_i - target_i|^2 (Horn's
// closed form). Needs at least 3 points; throws kInvalidArgument otherwise.
Pose align_rigid(std::span<const Vec3f> source, std::span<const Vec3f> target);

struct AbsoluteTrajectoryError {
  double rmse = 0.0;  // metres
  double mean = 0.0;
  double median = 0.0;
  double max = 0.0;
  size_t count = 0;
  Pose alignment;  // applied to the estimate: aligned_i = alignment * estimate_i
};
// Translational ATE of estimate_i against reference_i (same length, at least 1;
// at least 3 for kRigid). Throws kInvalidArgument otherwise.
AbsoluteTrajectoryError absolute_trajectory_error(std::span<const Pose> estimate, std::span<const Pose> reference,
                                                  TrajectoryAlignment alignment = TrajectoryAlignment::kRigid);

struct RelativePoseError {
  double translation_rmse = 0.0;  // metres per `delta` frames
  double translation_mean = 0.0;
  double rotation_rmse = 0.0;     // radians per `delta` frames
  double rotation_mean = 0.0;
  size_t count = 0;               // number of pose pairs (i, i + delta)
};
// RPE over all pairs (i, i + delta): E_i = (Q_i^-1 Q_{i+delta})^-1 (P_i^-1 P_{i+delta})
// with P the estimate and Q the reference. Throws kInvalidArgument when the
// lengths differ, delta is 0 or not less than the length.
RelativePoseError relative_pose_error(std::span<const Pose> estimate, std::span<const Pose> reference,
                                      size_t delta = 1);

// Angle of a rotation matrix, radians in [0, pi]; exact to float rounding for small angles too.
double rotation_angle(const Mat3f& rotation);

}  // namespace slamcast::dataset
