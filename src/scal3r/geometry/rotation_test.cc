#include "scal3r/geometry/rotation.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

using testing::EigenNear;

TEST(Rotation, QuaternionComponentOrders) {
  const Eigen::Quaterniond a = QuaternionFromXyzw(0.1, 0.2, 0.3, 0.9);
  const Eigen::Quaterniond b = QuaternionFromWxyz(0.9, 0.1, 0.2, 0.3);
  EXPECT_EQ(a.coeffs(), b.coeffs());
  EXPECT_EQ(a.w(), 0.9);
  EXPECT_EQ(a.x(), 0.1);
  EXPECT_THAT(QuaternionToXyzw(a), EigenNear(Eigen::Vector4d(0.1, 0.2, 0.3, 0.9), 0.0));
  EXPECT_THAT(QuaternionToWxyz(a), EigenNear(Eigen::Vector4d(0.9, 0.1, 0.2, 0.3), 0.0));
}

TEST(Rotation, QuaternionMatrixNormalises) {
  const Eigen::Quaterniond q = QuaternionFromWxyz(2.0, 0.0, 0.0, 2.0);  // 90 deg about z, |q| = 2.8
  const Eigen::Matrix3d R = RotationMatrixFromQuaternion(q);
  EXPECT_THAT(R, EigenNear(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ())
                               .toRotationMatrix(),
                           1e-15));
  EXPECT_THROW(RotationMatrixFromQuaternion(QuaternionFromWxyz(0, 0, 0, 0)), Error);
}

TEST(Rotation, SixDIsRowWiseGramSchmidt) {
  Eigen::Matrix<double, 6, 1> ab;
  ab << 2.0, 0.0, 0.0, 1.0, 3.0, 0.0;  // a along x; b in the x-y plane
  const Eigen::Matrix3d R = RotationFrom6d(ab);
  // Rows: x = a/|a| = e_x, z = x cross b / |.| = e_z, y = z cross x = e_y.
  EXPECT_THAT(R, EigenNear(Eigen::Matrix3d::Identity(), 1e-15));

  std::mt19937 rng(3);
  std::normal_distribution<double> normal;
  for (int i = 0; i < 20; ++i) {
    for (int k = 0; k < 6; ++k) ab(k) = normal(rng);
    const Eigen::Matrix3d M = RotationFrom6d(ab);
    EXPECT_THAT(Eigen::Matrix3d(M * M.transpose()), EigenNear(Eigen::Matrix3d::Identity(), 1e-14));
    EXPECT_NEAR(M.determinant(), 1.0, 1e-14);
    // The first ROW is a's direction (not the first column).
    EXPECT_THAT(Eigen::Vector3d(M.row(0).transpose()), EigenNear(ab.head<3>().normalized(), 1e-15));
    // b lies in the span of the first two rows.
    EXPECT_NEAR(M.row(2).dot(ab.tail<3>()), 0.0, 1e-14);
  }
}

TEST(Rotation, OrthonormalizeGivesNearestRotation) {
  std::mt19937 rng(4);
  const Eigen::Matrix3d R = SO3d::Random(rng).matrix();
  Eigen::Matrix3d noisy = R;
  noisy(1, 2) += 1e-4;
  noisy(2, 0) -= 2e-4;
  const Eigen::Matrix3d fixed = OrthonormalizeRotation(noisy);
  EXPECT_THAT(Eigen::Matrix3d(fixed * fixed.transpose()),
              EigenNear(Eigen::Matrix3d::Identity(), 1e-14));
  EXPECT_NEAR(fixed.determinant(), 1.0, 1e-14);
  EXPECT_LT((fixed - R).norm(), 3e-4);
  // A reflection is turned into a proper rotation.
  EXPECT_NEAR(OrthonormalizeRotation(-Eigen::Matrix3d::Identity()).determinant(), 1.0, 1e-14);
}

TEST(Rotation, AngleMatchesAxisAngleForRotations) {
  std::mt19937 rng(6);
  std::uniform_real_distribution<double> angle(0.0, M_PI);
  for (int i = 0; i < 50; ++i) {
    const double a = angle(rng);
    const Eigen::Vector3d axis = SO3d::Random(rng) * Eigen::Vector3d::UnitX();
    const Eigen::Matrix3d R = Eigen::AngleAxisd(a, axis).toRotationMatrix();
    EXPECT_NEAR(RotationAngleRad(R), a, 1e-12);
    const Eigen::Quaterniond q = QuaternionFromMatrixLikeScipy(R);
    EXPECT_NEAR(std::abs(q.dot(Eigen::Quaterniond(R))), 1.0, 1e-12);
  }
}

TEST(Rotation, AngleOfNonOrthonormalMatrixIsNotAcosOfTrace) {
  // A slightly scaled identity: the trace formula sees a rotation, the quaternion method does not.
  const Eigen::Matrix3d M = 0.9999999 * Eigen::Matrix3d::Identity();
  EXPECT_EQ(RotationAngleRad(M), 0.0);
  const double acos_angle = std::acos(std::min(1.0, (M.trace() - 1.0) / 2.0));
  EXPECT_GT(acos_angle, 1e-4);
}

}  // namespace
}  // namespace scal3r
