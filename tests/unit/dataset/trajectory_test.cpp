#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "slamcast/dataset/synthetic_sequence.h"
#include "slamcast/dataset/trajectory.h"
#include "test_util.h"

namespace slamcast::dataset {
namespace {

using test::expect_error;

Mat3f axis_angle(Vec3f axis, float angle) {
  const Vec3f a = normalized(axis);
  const float s = std::sin(angle / 2);
  return rotation_from_quaternion(a.x * s, a.y * s, a.z * s, std::cos(angle / 2));
}

void expect_rotation_near(const Mat3f& a, const Mat3f& b, float tol) {
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(a.m[i], b.m[i], tol) << i;
}

// The default synthetic path: a realistic, non-degenerate trajectory.
std::vector<Pose> reference_trajectory(size_t n) {
  std::vector<Pose> poses;
  CameraPath path;
  for (size_t i = 0; i < n; ++i) poses.push_back(path.pose_at(static_cast<double>(i) / 10.0));
  return poses;
}

TEST(Quaternion, RoundTripsRotations) {
  std::mt19937 rng(5);
  std::normal_distribution<float> g;
  for (int i = 0; i < 200; ++i) {
    const Mat3f r = axis_angle({g(rng), g(rng), g(rng)}, std::uniform_real_distribution<float>(0, 3.14f)(rng));
    const auto q = quaternion_from_rotation(r);
    EXPECT_GE(q[3], 0.0);
    EXPECT_NEAR(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3], 1.0, 1e-9);
    expect_rotation_near(rotation_from_quaternion(q[0], q[1], q[2], q[3]), r, 2e-6f);
  }
  const auto id = quaternion_from_rotation(Mat3f::identity());
  EXPECT_NEAR(id[3], 1.0, 1e-12);
  // Not normalised: normalised first. (0, 0, 1, 1) is 90 degrees about z.
  const Mat3f z90 = rotation_from_quaternion(0, 0, 2, 2);
  EXPECT_NEAR(z90(0, 1), -1.0f, 1e-6f);
  EXPECT_NEAR(z90(1, 0), 1.0f, 1e-6f);
  expect_error([] { rotation_from_quaternion(0, 0, 0, 0); }, ErrorCode::kInvalidArgument, "quaternion");
}

TEST(TumTrajectory, FileRoundTrip) {
  test::TempDir dir;
  std::vector<TimedPose> poses;
  const auto ref = reference_trajectory(50);
  for (size_t i = 0; i < ref.size(); ++i) poses.push_back({1305031102.175304 + i * 0.01, ref[i]});
  write_tum_trajectory(dir / "t.txt", poses);
  const auto back = read_tum_trajectory(dir / "t.txt");
  ASSERT_EQ(back.size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_NEAR(back[i].timestamp, poses[i].timestamp, 1e-6);
    EXPECT_NEAR(norm(back[i].pose.translation - poses[i].pose.translation), 0.0f, 1e-6f);
    expect_rotation_near(back[i].pose.rotation, poses[i].pose.rotation, 1e-6f);
  }
}

TEST(TumTrajectory, ReportsMalformedLinesWithFileAndLine) {
  test::TempDir dir;
  test::write_file(dir / "ok.txt", "# comment\n\n1.0 1 2 3 0 0 0 1  # trailing comment\r\n2.0 1 2 3 0 0 0 1\n");
  EXPECT_EQ(read_tum_trajectory(dir / "ok.txt").size(), 2u);
  test::write_file(dir / "short.txt", "# c\n1.0 1 2 3 0 0 0 1\n2.0 1 2 3 0 0 1\n");
  expect_error([&] { read_tum_trajectory(dir / "short.txt"); }, ErrorCode::kInvalidArgument, "short.txt' line 3");
  test::write_file(dir / "word.txt", "1.0 1 2 x 0 0 0 1\n");
  expect_error([&] { read_tum_trajectory(dir / "word.txt"); }, ErrorCode::kInvalidArgument, "'x' is not a number");
  test::write_file(dir / "zero.txt", "1.0 1 2 3 0 0 0 0\n");
  expect_error([&] { read_tum_trajectory(dir / "zero.txt"); }, ErrorCode::kInvalidArgument, "line 1");
  expect_error([&] { read_tum_trajectory(dir / "none.txt"); }, ErrorCode::kNotFound, "none.txt");
}

TEST(Ate, IsZeroForTheSameTrajectoryAndForARigidlyMovedOneAfterAlignment) {
  const auto ref = reference_trajectory(100);
  const auto same = absolute_trajectory_error(ref, ref, TrajectoryAlignment::kNone);
  EXPECT_EQ(same.rmse, 0.0);
  EXPECT_EQ(same.count, 100u);

  Pose t;
  t.rotation = axis_angle({0.2f, -0.4f, 1.0f}, 0.7f);
  t.translation = {0.5f, -1.0f, 2.0f};
  std::vector<Pose> moved;
  for (const Pose& p : ref) moved.push_back(t * p);
  EXPECT_GT(absolute_trajectory_error(moved, ref, TrajectoryAlignment::kNone).rmse, 1.0);
  const auto rigid = absolute_trajectory_error(moved, ref, TrajectoryAlignment::kRigid);
  EXPECT_LT(rigid.rmse, 1e-5);
  const Pose inv = t.inverse();
  expect_rotation_near(rigid.alignment.rotation, inv.rotation, 1e-5f);
  EXPECT_LT(norm(rigid.alignment.translation - inv.translation), 1e-5f);
  EXPECT_LT(absolute_trajectory_error(moved, ref, TrajectoryAlignment::kFirstPose).rmse, 1e-5);
}

TEST(Ate, MeasuresKnownPerturbations) {
  const auto ref = reference_trajectory(101);
  // Offsets of known length in alternating directions: rmse = sqrt(mean of squares).
  std::vector<Pose> est = ref;
  double sum_sq = 0, max = 0;
  std::vector<double> lengths;
  for (size_t i = 0; i < est.size(); ++i) {
    const double len = 0.002 + 0.0001 * static_cast<double>(i % 17);
    const Vec3f dir = i % 3 == 0 ? Vec3f{1, 0, 0} : i % 3 == 1 ? Vec3f{0, -1, 0} : Vec3f{0, 0, 1};
    est[i].translation += dir * static_cast<float>(len);
    sum_sq += len * len;
    max = std::max(max, len);
    lengths.push_back(len);
  }
  std::sort(lengths.begin(), lengths.end());
  const auto ate = absolute_trajectory_error(est, ref, TrajectoryAlignment::kNone);
  EXPECT_NEAR(ate.rmse, std::sqrt(sum_sq / 101.0), 1e-6);
  EXPECT_NEAR(ate.max, max, 1e-6);
  EXPECT_NEAR(ate.median, lengths[50], 1e-6);
  // Alignment can only reduce the error.
  EXPECT_LE(absolute_trajectory_error(est, ref, TrajectoryAlignment::kRigid).rmse, ate.rmse + 1e-9);
}

TEST(Ate, RefusesMismatchedOrTooShortTrajectories) {
  const auto ref = reference_trajectory(5);
  const std::vector<Pose> two(ref.begin(), ref.begin() + 2);
  expect_error([&] { absolute_trajectory_error(two, ref); }, ErrorCode::kInvalidArgument, "2 poses");
  expect_error([&] { absolute_trajectory_error(two, two, TrajectoryAlignment::kRigid); }, ErrorCode::kInvalidArgument,
               "at least 3");
  expect_error([&] { absolute_trajectory_error({}, {}, TrajectoryAlignment::kNone); }, ErrorCode::kInvalidArgument,
               "empty");
  EXPECT_LT(absolute_trajectory_error(two, two, TrajectoryAlignment::kFirstPose).rmse, 1e-6);
}

TEST(Rpe, MeasuresAConstantDrift) {
  const auto ref = reference_trajectory(60);
  // Each step of the estimate carries an extra 1 mm along camera x and 0.01 rad about camera y.
  Pose step;
  step.rotation = axis_angle({0, 1, 0}, 0.01f);
  step.translation = {0.001f, 0, 0};
  std::vector<Pose> est{ref[0]};
  for (size_t i = 1; i < ref.size(); ++i) {
    const Pose motion = ref[i - 1].inverse() * ref[i];
    est.push_back(est.back() * step * motion);
  }
  // The error of one step is motion^-1 * step * motion: a rotation of 0.01 rad and a translation of about 1 mm.
  const auto rpe = relative_pose_error(est, ref, 1);
  EXPECT_EQ(rpe.count, 59u);
  EXPECT_NEAR(rpe.rotation_rmse, 0.01, 1e-4);
  EXPECT_NEAR(rpe.rotation_mean, 0.01, 1e-4);
  EXPECT_GT(rpe.translation_rmse, 0.0005);
  EXPECT_LT(rpe.translation_rmse, 0.05);
  const auto perfect = relative_pose_error(ref, ref, 5);
  EXPECT_LT(perfect.translation_rmse, 1e-6);
  EXPECT_LT(perfect.rotation_rmse, 1e-3);
  expect_error([&] { relative_pose_error(ref, ref, 0); }, ErrorCode::kInvalidArgument, "delta 0");
  expect_error([&] { relative_pose_error(ref, ref, 60); }, ErrorCode::kInvalidArgument, "delta 60");
}

TEST(Rpe, TranslationDriftWithoutRotationIsExact) {
  // Pure translations: the error of every step is exactly the extra offset.
  std::vector<Pose> ref, est;
  for (int i = 0; i < 20; ++i) {
    Pose p;
    p.translation = {0.1f * i, 0, 0};
    ref.push_back(p);
    p.translation.y = 0.002f * i;
    est.push_back(p);
  }
  const auto rpe = relative_pose_error(est, ref, 2);
  EXPECT_NEAR(rpe.translation_rmse, 0.004, 1e-6);
  EXPECT_NEAR(rpe.translation_mean, 0.004, 1e-6);
  EXPECT_EQ(rpe.rotation_rmse, 0.0);
}

TEST(MatchTrajectories, PairsByTimestamp) {
  const auto ref = reference_trajectory(10);
  std::vector<TimedPose> gt, est;
  for (size_t i = 0; i < 10; ++i) gt.push_back({i * 0.1, ref[i]});
  for (size_t i = 0; i < 10; i += 2) est.push_back({i * 0.1 + 0.005, ref[i]});
  est.push_back({5.0, ref[0]});  // no reference near it
  const auto m = match_trajectories(est, gt);
  ASSERT_EQ(m.estimate.size(), 5u);
  for (size_t k = 0; k < 5; ++k) EXPECT_EQ(m.reference[k].translation, ref[2 * k].translation);
}

TEST(RotationAngle, OfKnownRotations) {
  EXPECT_NEAR(rotation_angle(Mat3f::identity()), 0.0, 1e-7);
  EXPECT_NEAR(rotation_angle(axis_angle({1, 2, 3}, 0.5f)), 0.5, 1e-4);
  EXPECT_NEAR(rotation_angle(axis_angle({0, 0, 1}, 3.1f)), 3.1, 1e-3);
}

// The CPU/GPU tracking oracle compares poses to thousandths of a degree: the angle between two
// float rotations must not read float rounding as a rotation.
TEST(RotationAngle, ResolvesSmallAnglesBetweenFloatRotations) {
  std::mt19937 rng(7);
  std::normal_distribution<float> g;
  for (int i = 0; i < 200; ++i) {
    const Vec3f axis{g(rng), g(rng), g(rng)};
    const Mat3f r = axis_angle(axis, std::uniform_real_distribution<float>(0, 3.1f)(rng));
    EXPECT_NEAR(rotation_angle(r.transposed() * r), 0.0, 1e-6) << i;
    const double small = 1e-5 * (1 + i % 10);  // 0.0006 to 0.006 degrees
    EXPECT_NEAR(rotation_angle(r.transposed() * (r * axis_angle(axis, static_cast<float>(small)))), small, 1e-6) << i;
  }
}

}  // namespace
}  // namespace slamcast::dataset
