// Reconstruction metrics on analytic shapes with exact expected values, ICP and the scale/shift
// alignment on known transforms.
#include "scal3r/eval/reconstruction_metrics.h"

#include <cmath>
#include <random>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

namespace scal3r {
namespace {

// An n x n grid on the plane z = z0 with spacing h.
PointCloud3f Plane(int n, double h, double z0) {
  PointCloud3f c;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) c.emplace_back(static_cast<float>(i * h), static_cast<float>(j * h), static_cast<float>(z0));
  }
  return c;
}

// Points of a sphere of radius r on a latitude-longitude grid (same directions for every r).
PointCloud3f Sphere(double r, int rings = 60, int segments = 120) {
  PointCloud3f c;
  for (int i = 1; i < rings; ++i) {
    const double theta = M_PI * i / rings;
    for (int j = 0; j < segments; ++j) {
      const double phi = 2.0 * M_PI * j / segments;
      c.emplace_back(static_cast<float>(r * std::sin(theta) * std::cos(phi)),
                     static_cast<float>(r * std::sin(theta) * std::sin(phi)), static_cast<float>(r * std::cos(theta)));
    }
  }
  return c;
}

TEST(ReconstructionMetrics, PlaneAgainstShiftedPlane) {
  const PointCloud3f gt = Plane(40, 0.01, 0.0);
  const PointCloud3f pred = Plane(40, 0.01, 0.003);
  const ReconstructionMetrics m = ComputeReconstructionMetrics(pred, gt);
  EXPECT_NEAR(m.accuracy_mean, 0.003, 1e-7);
  EXPECT_NEAR(m.accuracy_median, 0.003, 1e-7);
  EXPECT_NEAR(m.completeness_mean, 0.003, 1e-7);
  EXPECT_NEAR(m.completeness_median, 0.003, 1e-7);
  EXPECT_NEAR(m.nc_mean, 1.0, 1e-6);
  EXPECT_NEAR(m.nc_median, 1.0, 1e-6);
  EXPECT_EQ(m.predicted_points, 1600u);
  // Half of the prediction missing: accuracy unchanged, completeness of the uncovered half grows.
  PointCloud3f half;
  for (const auto& p : pred) {
    if (p.x() < 0.195f) half.push_back(p);
  }
  const ReconstructionMetrics h = ComputeReconstructionMetrics(half, gt);
  EXPECT_NEAR(h.accuracy_mean, 0.003, 1e-7);
  EXPECT_GT(h.completeness_mean, 0.05);
  // Completeness of a ground-truth point at column i >= 20 is |(i - 19) h, 0, 0.003|: the exact mean.
  double expected = 0.0;
  for (int i = 0; i < 40; ++i) expected += std::hypot(std::max(0, i - 19) * 0.01, 0.003);
  EXPECT_NEAR(h.completeness_mean, expected / 40.0, 1e-6);
}

TEST(ReconstructionMetrics, SphereAgainstLargerAndNoisySphere) {
  const PointCloud3f gt = Sphere(1.0);
  const ReconstructionMetrics m = ComputeReconstructionMetrics(Sphere(1.02), gt);
  // Same directions: every nearest neighbour is the radial one, 0.02 away.
  EXPECT_NEAR(m.accuracy_mean, 0.02, 1e-6);
  EXPECT_NEAR(m.completeness_median, 0.02, 1e-6);
  EXPECT_GT(m.nc_mean, 0.99);  // PCA normals of a sphere patch are radial up to its curvature
  // Radial noise of sigma 0.005: accuracy ~ E|N(0, s)| = s sqrt(2 / pi), normals less consistent.
  PointCloud3f noisy = gt;
  std::mt19937 rng(7);
  std::normal_distribution<float> noise(0.0f, 0.005f);
  for (auto& p : noisy) p *= 1.0f + noise(rng);
  const ReconstructionMetrics n = ComputeReconstructionMetrics(noisy, gt);
  EXPECT_NEAR(n.accuracy_mean, 0.005 * std::sqrt(2.0 / M_PI), 4e-4);
  EXPECT_LT(n.nc_mean, m.nc_mean);
  EXPECT_GT(n.nc_mean, 0.8);
}

TEST(ReconstructionMetrics, NormalsAndMedians) {
  const PointCloud3f n = EstimateNormals(Plane(10, 0.1, 1.0));
  for (const auto& v : n) EXPECT_NEAR(std::abs(v.z()), 1.0, 1e-6);
  // Two points: fewer than 3 neighbours -> (0, 0, 1) as Open3D.
  const PointCloud3f two = EstimateNormals({Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(1, 0, 0)});
  EXPECT_EQ(two[0], Eigen::Vector3f::UnitZ());
  // NumPy's median of an even count is the mean of the middle two: distances 1, 2, 3, 4 -> 2.5.
  const PointCloud3f gt = {Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(100, 0, 0), Eigen::Vector3f(200, 0, 0),
                           Eigen::Vector3f(300, 0, 0)};
  const PointCloud3f pred = {Eigen::Vector3f(0, 0, 1), Eigen::Vector3f(100, 0, 2), Eigen::Vector3f(200, 0, 3),
                             Eigen::Vector3f(300, 0, 4)};
  const ReconstructionMetrics m = ComputeReconstructionMetrics(pred, gt);
  EXPECT_DOUBLE_EQ(m.accuracy_mean, 2.5);
  EXPECT_DOUBLE_EQ(m.accuracy_median, 2.5);
  EXPECT_THROW(ComputeReconstructionMetrics({}, gt), std::exception);
}

TEST(ReconstructionMetrics, IcpRecoversARigidMotion) {
  // Random points on a bumpy surface (no symmetry that lets the clouds slide).
  PointCloud3f target;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (int i = 0; i < 20000; ++i) {
    const float x = u(rng), y = u(rng);
    target.emplace_back(x, y, 0.15f * std::sin(6.0f * x) * std::cos(5.0f * y) + 0.1f * x * y);
  }
  Eigen::Matrix4d motion = Eigen::Matrix4d::Identity();
  motion.topLeftCorner<3, 3>() = Eigen::AngleAxisd(0.03, Eigen::Vector3d(0.3, 1, 0.2).normalized()).toRotationMatrix();
  motion.topRightCorner<3, 1>() = Eigen::Vector3d(0.015, -0.01, 0.01);
  PointCloud3f source;
  const Eigen::Matrix4d inverse = motion.inverse();
  for (size_t i = 0; i < target.size(); i += 4) {
    source.push_back((inverse * target[i].cast<double>().homogeneous()).head<3>().cast<float>());
  }
  const IcpResult r = AlignIcpPointToPoint(source, target);
  EXPECT_LT((r.target_from_source - motion).cwiseAbs().maxCoeff(), 2e-3);
  EXPECT_GT(r.fitness, 0.99);
  EXPECT_LT(r.inlier_rmse, 1e-3);
  EXPECT_GT(r.iterations, 1);
  EXPECT_LE(r.iterations, 30);
  // Beyond the correspondence distance nothing matches and nothing moves.
  IcpOptions far;
  far.max_correspondence_distance = 1e-5;
  PointCloud3f shifted = target;
  for (auto& p : shifted) p.z() += 0.01f;
  const IcpResult none = AlignIcpPointToPoint(shifted, target, far);
  EXPECT_TRUE(none.target_from_source.isIdentity());
  EXPECT_EQ(none.fitness, 0.0);
}

TEST(ReconstructionMetrics, ScaleShiftInvariantAlignment) {
  // pred = 0.5 * gt shifted along z: the alignment restores the ground truth exactly.
  PointCloud3f gt = Sphere(1.0, 10, 20);
  for (auto& p : gt) p.z() += 3.0f;
  PointCloud3f pred = gt;
  for (auto& p : pred) {
    p *= 0.5f;
    p.z() += 7.0f;
  }
  const double s = AlignScaleShiftInvariant(gt, &pred);
  EXPECT_NEAR(s, 2.0, 1e-5);
  for (size_t i = 0; i < gt.size(); ++i) EXPECT_LT((pred[i] - gt[i]).norm(), 1e-5f) << i;
  // Only z is shifted, and the medians are torch's lower ones (NumPy's would give gz = 1.5 and a
  // spread of 2.2 here): worked by hand.
  const PointCloud3f g = {Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(1, 0, 1), Eigen::Vector3f(0, 1, 2),
                          Eigen::Vector3f(1, 1, 3)};
  PointCloud3f q = {Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(2, 0, 0), Eigen::Vector3f(0, 2, 0),
                    Eigen::Vector3f(2, 2, 10)};
  EXPECT_DOUBLE_EQ(AlignScaleShiftInvariant(g, &q), 0.5);
  const PointCloud3f expected = {Eigen::Vector3f(0, 0, 1), Eigen::Vector3f(1, 0, 1), Eigen::Vector3f(0, 1, 1),
                                 Eigen::Vector3f(1, 1, 6)};
  for (size_t i = 0; i < q.size(); ++i) EXPECT_LT((q[i] - expected[i]).norm(), 1e-6f) << i;
  PointCloud3f shorter(3, Eigen::Vector3f::Zero());
  EXPECT_THROW(AlignScaleShiftInvariant(gt, &shorter), std::exception);
}

}  // namespace
}  // namespace scal3r
