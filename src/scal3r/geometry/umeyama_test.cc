#include "scal3r/geometry/umeyama.h"

#include <random>

#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

using testing::LieGroupNear;

Eigen::Matrix3Xd RandomPoints(std::mt19937& rng, int n) {
  std::normal_distribution<double> normal(0.0, 2.0);
  Eigen::Matrix3Xd points(3, n);
  for (int i = 0; i < n; ++i) points.col(i) = Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
  return points;
}

Eigen::Matrix3Xd Transform(const Sim3d& T, const Eigen::Matrix3Xd& points) {
  Eigen::Matrix3Xd out(3, points.cols());
  for (int i = 0; i < points.cols(); ++i) out.col(i) = T * Eigen::Vector3d(points.col(i));
  return out;
}

TEST(Umeyama, RecoversExactSimilarity) {
  std::mt19937 rng(31);
  for (int trial = 0; trial < 10; ++trial) {
    const Sim3d dst_from_src = Sim3d::Random(rng);
    const Eigen::Matrix3Xd src = RandomPoints(rng, 50);
    const Eigen::Matrix3Xd dst = Transform(dst_from_src, src);
    EXPECT_THAT(EstimateUmeyama(src, dst, /*with_scale=*/true), LieGroupNear(dst_from_src, 1e-10));
  }
}

TEST(Umeyama, WithoutScaleRecoversRigid) {
  std::mt19937 rng(32);
  const Rigid3d dst_from_src = Rigid3d::Random(rng);
  const Eigen::Matrix3Xd src = RandomPoints(rng, 20);
  const Eigen::Matrix3Xd dst = Transform(Sim3d(dst_from_src), src);
  const Sim3d estimate = EstimateUmeyama(src, dst, /*with_scale=*/false);
  EXPECT_EQ(estimate.scale(), 1.0);
  EXPECT_THAT(estimate, LieGroupNear(Sim3d(dst_from_src), 1e-10));
}

TEST(Umeyama, NoisyFitIsLeastSquares) {
  // Perturbing the estimate in any direction must not lower the cost.
  std::mt19937 rng(33);
  const Sim3d truth = Sim3d::Random(rng);
  const Eigen::Matrix3Xd src = RandomPoints(rng, 30);
  Eigen::Matrix3Xd dst = Transform(truth, src);
  std::normal_distribution<double> noise(0.0, 0.05);
  for (int i = 0; i < dst.cols(); ++i) dst.col(i) += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
  const Sim3d estimate = EstimateUmeyama(src, dst, true);
  const auto cost = [&](const Sim3d& T) { return (Transform(T, src) - dst).squaredNorm(); };
  const double best = cost(estimate);
  for (int i = 0; i < 7; ++i) {
    for (double h : {1e-4, -1e-4}) {
      Vector7d d = Vector7d::Zero();
      d(i) = h;
      EXPECT_GE(cost(estimate.Compose(Sim3d::Exp(d))), best);
    }
  }
}

TEST(Umeyama, RejectsDegenerateInput) {
  Eigen::Matrix3Xd same(3, 5);
  same.colwise() = Eigen::Vector3d(1, 2, 3);
  EXPECT_THROW(EstimateUmeyama(same, same, true), Error);
  Eigen::Matrix3Xd line(3, 5);
  for (int i = 0; i < 5; ++i) line.col(i) = Eigen::Vector3d(i, 0, 0);
  EXPECT_THROW(EstimateUmeyama(line, line, true), Error);
  EXPECT_THROW(EstimateUmeyama(Eigen::Matrix3Xd(3, 4), Eigen::Matrix3Xd(3, 5), true), Error);
}

}  // namespace
}  // namespace scal3r
