#include "scal3r/backend/scal3r_factors.h"

#include <cmath>

#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"

namespace scal3r {
namespace {

TEST(Scal3rFactors, RelativePoseFactorInvertsAndScalesWithGap) {
  const Rigid3d cur_from_ref(SO3d::Exp(Eigen::Vector3d(0.1, 0.0, 0.0)), Eigen::Vector3d(1, 2, 3));
  const PoseGraphFactor f = RelativePoseFactor(3, 7, cur_from_ref);
  EXPECT_EQ(f.a, 3);
  EXPECT_EQ(f.b, 7);
  EXPECT_THAT(f.measured, testing::LieGroupNear(cur_from_ref.Inverse(), 1e-12));
  // gap 4: sigma = 0.5 * 4^0.5 = 1 -> W = I.
  EXPECT_NEAR(f.sqrt_information(0, 0), 1.0, 1e-12);
  EXPECT_NEAR(f.sqrt_information(5, 5), 1.0, 1e-12);
  EXPECT_EQ(f.robust.type, RobustKernel::Type::kHuber);
  EXPECT_DOUBLE_EQ(f.robust.k, 1.345);
  // The factor is satisfied by poses with world_from_cur = world_from_ref * inv(cur_from_ref).
  const Rigid3d world_from_ref(SO3d::Exp(Eigen::Vector3d(0, 0.3, 0)), Eigen::Vector3d(5, 0, 0));
  const Rigid3d world_from_cur = world_from_ref * cur_from_ref.Inverse();
  EXPECT_LT(FactorCost(f, world_from_ref, world_from_cur), 1e-20);
}

TEST(Scal3rFactors, IdentityPriorsAndLoops) {
  const PoseGraphFactor identity = IdentityFactor(4, 5);
  EXPECT_NEAR(identity.sqrt_information(0, 0), 1.0 / 5e-4, 1e-6);
  EXPECT_EQ(identity.robust.type, RobustKernel::Type::kHuber);
  const PoseGraphFactor weak = WeakPrior(2, Rigid3d());
  EXPECT_EQ(weak.kind, PoseGraphFactor::Kind::kPrior);
  EXPECT_NEAR(weak.sqrt_information(0, 0), 2.0, 1e-12);
  EXPECT_NEAR(weak.sqrt_information(3, 3), 0.5, 1e-12);
  EXPECT_NEAR(AnchorPrior(0, Rigid3d()).sqrt_information(4, 4), 1e6, 1e-3);
  // Loops: accepted with gap-1 noise, rejected above 45 degrees or 20 units.
  const auto ok = LoopFactor(10, 500, Rigid3d(SO3d::Exp(Eigen::Vector3d(0, 0.5, 0)), Eigen::Vector3d(3, 0, 0)));
  ASSERT_TRUE(ok.has_value());
  EXPECT_NEAR(ok->sqrt_information(0, 0), 2.0, 1e-12);
  EXPECT_FALSE(LoopFactor(10, 500, Rigid3d(SO3d::Exp(Eigen::Vector3d(0, 0.8, 0)), Eigen::Vector3d::Zero())));
  EXPECT_FALSE(LoopFactor(10, 500, Rigid3d(SO3d(), Eigen::Vector3d(21, 0, 0))));
}

}  // namespace
}  // namespace scal3r
