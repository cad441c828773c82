#include "scal3r/geometry/rigid3.h"

#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"

namespace scal3r {
namespace {

using testing::EigenNear;
using testing::LieGroupNear;

TEST(Rigid3d, ExpOfPureTranslationIsTranslation) {
  Vector6d xi;
  xi << 0, 0, 0, 1.0, -2.0, 3.0;
  const Rigid3d T = Rigid3d::Exp(xi);
  EXPECT_THAT(T.translation(), EigenNear(Eigen::Vector3d(1.0, -2.0, 3.0), 0.0));
  EXPECT_THAT(T.rotation().matrix(), EigenNear(Eigen::Matrix3d::Identity(), 0.0));
}

TEST(Rigid3d, ExpIsTheFullSe3Exponential) {
  // A screw motion: rotation by pi/2 about z with v along x. The full SE(3) exponential moves the
  // origin along the arc: t = Jl(w) v = (sin(t)/t, (1 - cos(t))/t, 0) for |v| = 1.
  Vector6d xi;
  xi << 0, 0, M_PI / 2, 1.0, 0, 0;
  const Rigid3d T = Rigid3d::Exp(xi);
  const double t = M_PI / 2;
  EXPECT_THAT(T.translation(),
              EigenNear(Eigen::Vector3d(std::sin(t) / t, (1 - std::cos(t)) / t, 0.0), 1e-15));
}

TEST(Rigid3d, TangentIsRotationFirst) {
  Vector6d xi;
  xi << 0.1, 0.2, 0.3, 0, 0, 0;
  const Rigid3d T = Rigid3d::Exp(xi);
  EXPECT_THAT(T.translation(), EigenNear(Eigen::Vector3d::Zero(), 0.0));
  EXPECT_THAT(T.rotation().Log(), EigenNear(Eigen::Vector3d(0.1, 0.2, 0.3), 1e-15));
}

TEST(Rigid3d, TransformPointJacobians) {
  std::mt19937 rng(5);
  for (int trial = 0; trial < 10; ++trial) {
    const Rigid3d T = Rigid3d::Random(rng);
    const Eigen::Vector3d p = testing::RandomTangent<SO3d>(rng, 3.0);
    Eigen::Matrix<double, 3, 6> H_pose;
    Eigen::Matrix3d H_point;
    const Eigen::Vector3d y = T.TransformPoint(p, &H_pose, &H_point);
    EXPECT_THAT(y, EigenNear(Eigen::Vector3d(T.ToMatrix().topLeftCorner<3, 3>() * p +
                                             T.translation()),
                             1e-14));
    Eigen::Matrix<double, 3, 6> numeric_pose;
    Eigen::Matrix3d numeric_point;
    const double h = 1e-6;
    for (int i = 0; i < 6; ++i) {
      Vector6d d = Vector6d::Zero();
      d(i) = h;
      numeric_pose.col(i) = (T.Compose(Rigid3d::Exp(d)) * p - T.Compose(Rigid3d::Exp(-d)) * p) /
                            (2 * h);
    }
    for (int i = 0; i < 3; ++i) {
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      d(i) = h;
      numeric_point.col(i) = (T * (p + d) - T * (p - d)) / (2 * h);
    }
    EXPECT_THAT(H_pose, EigenNear(numeric_pose, 1e-8));
    EXPECT_THAT(H_point, EigenNear(numeric_point, 1e-8));
  }
}

TEST(Rigid3d, MatrixRoundTrip) {
  std::mt19937 rng(9);
  const Rigid3d T = Rigid3d::Random(rng);
  EXPECT_THAT(Rigid3d::FromMatrix(T.ToMatrix()), LieGroupNear(T, 1e-14));
  EXPECT_THAT(Rigid3d::FromMatrix(Matrix3x4d(T.ToMatrix().topRows<3>())), LieGroupNear(T, 1e-14));
}

TEST(Rigid3d, NamesComposeLikeFrames) {
  // world_from_cam * cam_from_body = world_from_body, applied to a point in the body frame.
  std::mt19937 rng(13);
  const Rigid3d world_from_cam = Rigid3d::Random(rng);
  const Rigid3d cam_from_body = Rigid3d::Random(rng);
  const Eigen::Vector3d point_in_body(0.5, 0.1, -0.2);
  const Eigen::Vector3d point_in_world = world_from_cam * (cam_from_body * point_in_body);
  EXPECT_THAT(Eigen::Vector3d((world_from_cam * cam_from_body) * point_in_body),
              EigenNear(point_in_world, 1e-14));
}

}  // namespace
}  // namespace scal3r
