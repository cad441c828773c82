#include "scal3r/geometry/so3.h"

#include <cmath>

#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"

namespace scal3r {
namespace {

using testing::EigenNear;

TEST(SO3d, ExpOfAxisAngleIsRodrigues) {
  const Eigen::Vector3d axis = Eigen::Vector3d(1.0, -2.0, 0.5).normalized();
  const double angle = 0.7;
  const Eigen::Matrix3d expected = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
  EXPECT_THAT(SO3d::Exp(angle * axis).matrix(), EigenNear(expected, 1e-15));
}

TEST(SO3d, LogAtPiHasAnglePi) {
  const Eigen::Vector3d axis = Eigen::Vector3d(0.0, 1.0, 1.0).normalized();
  const SO3d R(Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, axis)));
  const Eigen::Vector3d omega = R.Log();
  EXPECT_NEAR(omega.norm(), M_PI, 1e-12);
  EXPECT_NEAR(std::abs(omega.normalized().dot(axis)), 1.0, 1e-12);
  // The inverse right Jacobian stays finite at pi.
  EXPECT_TRUE(SO3d::RightJacobianInverse(omega).allFinite());
}

TEST(SO3d, FromMatrixReorthonormalises) {
  Eigen::Matrix3d R = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  R(0, 0) += 1e-6;  // as in six-digit text files
  const SO3d rotation = SO3d::FromMatrix(R);
  const Eigen::Matrix3d M = rotation.matrix();
  EXPECT_THAT(Eigen::Matrix3d(M * M.transpose()), EigenNear(Eigen::Matrix3d::Identity(), 1e-14));
  EXPECT_THAT(M, EigenNear(R, 1e-6));
}

TEST(SO3d, ActsOnPointsLikeItsMatrix) {
  std::mt19937 rng(11);
  const SO3d R = SO3d::Random(rng);
  const Eigen::Vector3d p(0.3, -1.0, 2.0);
  EXPECT_THAT(Eigen::Vector3d(R * p), EigenNear(Eigen::Vector3d(R.matrix() * p), 1e-15));
}

}  // namespace
}  // namespace scal3r
