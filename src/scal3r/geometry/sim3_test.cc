#include "scal3r/geometry/sim3.h"

#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

using testing::EigenNear;
using testing::LieGroupNear;

TEST(Sim3d, ActsAsScaledRigidTransform) {
  std::mt19937 rng(21);
  const Sim3d T = Sim3d::Random(rng);
  const Eigen::Vector3d p(1.0, 2.0, -0.5);
  const Eigen::Vector3d expected = T.scale() * (T.rotation().matrix() * p) + T.translation();
  EXPECT_THAT(Eigen::Vector3d(T * p), EigenNear(expected, 1e-14));
  EXPECT_THAT(Eigen::Vector3d((T.ToMatrix() * p.homogeneous()).head<3>()),
              EigenNear(expected, 1e-14));
}

TEST(Sim3d, ExpWithZeroScaleMatchesRigid) {
  std::mt19937 rng(22);
  const Vector6d xi6 = testing::RandomTangent<Rigid3d>(rng, 1.0);
  Vector7d xi7;
  xi7 << xi6, 0.0;
  EXPECT_THAT(Sim3d::Exp(xi7), LieGroupNear(Sim3d(Rigid3d::Exp(xi6)), 1e-13));
}

TEST(Sim3d, ExpOfLogScaleIsScale) {
  Vector7d xi = Vector7d::Zero();
  xi(6) = std::log(2.5);
  EXPECT_NEAR(Sim3d::Exp(xi).scale(), 2.5, 1e-15);
}

TEST(Sim3d, MatrixRoundTrip) {
  std::mt19937 rng(23);
  const Sim3d T = Sim3d::Random(rng);
  EXPECT_THAT(Sim3d::FromMatrix(T.ToMatrix()), LieGroupNear(T, 1e-13));
}

TEST(Sim3d, RejectsNonPositiveScale) {
  EXPECT_THROW(Sim3d(0.0, SO3d(), Eigen::Vector3d::Zero()), Error);
  EXPECT_THROW(Sim3d(-1.0, SO3d(), Eigen::Vector3d::Zero()), Error);
}

}  // namespace
}  // namespace scal3r
