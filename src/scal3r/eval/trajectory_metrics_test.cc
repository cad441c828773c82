#include "scal3r/eval/trajectory_metrics.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

// Poses along the x axis at the given positions, identity rotations.
Trajectory Line(const std::vector<double>& xs) {
  Trajectory t;
  for (double x : xs) {
    Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
    pose(0, 3) = x;
    t.world_from_cam.push_back(pose);
  }
  return t;
}

TEST(Ape, TranslationErrorIsPositionDistance) {
  const Trajectory reference = Line({0, 1, 2, 3});
  Trajectory estimate = Line({0, 1, 2, 3});
  estimate.world_from_cam[2](1, 3) = 0.5;
  const TrajectoryMetricResult r = ComputeApe(reference, estimate, ApeOptions());
  EXPECT_EQ(r.errors, (std::vector<double>{0, 0, 0.5, 0}));
  EXPECT_DOUBLE_EQ(r.stats.rmse, 0.25);
}

TEST(Ape, Sim3AlignmentRemovesScaleAndOffset) {
  // A square with a lifted corner, and a copy scaled by 2 and shifted.
  Trajectory reference = Line({0, 1, 1, 0});
  reference.world_from_cam[2](1, 3) = 1.0;
  reference.world_from_cam[3](1, 3) = 1.0;
  reference.world_from_cam[3](2, 3) = 0.5;
  Trajectory estimate = reference;
  for (auto& pose : estimate.world_from_cam) {
    pose.topRightCorner<3, 1>() = 2.0 * pose.topRightCorner<3, 1>() + Eigen::Vector3d(10, 0, 0);
  }
  // Collinear positions cannot be aligned.
  ApeOptions options;
  options.alignment = AlignmentMode::kSim3;
  EXPECT_THROW(ComputeApe(Line({0, 1, 2}), Line({0, 2, 4}), options), Error);
  options.alignment = AlignmentMode::kSim3;
  const TrajectoryMetricResult r = ComputeApe(reference, estimate, options);
  EXPECT_NEAR(r.alignment.ref_from_est.scale(), 0.5, 1e-6);
  EXPECT_LT(r.stats.max, 1e-9);
}

TEST(Ape, RotationAngleRelation) {
  const Trajectory reference = Line({0, 1});
  Trajectory estimate = Line({0, 1});
  estimate.world_from_cam[1].topLeftCorner<3, 3>() =
      Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  ApeOptions options;
  options.relation = PoseRelation::kRotationAngleDeg;
  const TrajectoryMetricResult r = ComputeApe(reference, estimate, options);
  EXPECT_NEAR(r.errors[1], 0.1 * 180.0 / M_PI, 1e-12);
  EXPECT_EQ(r.errors[0], 0.0);
}

TEST(RpePairs, FramesConsecutiveAreStrided) {
  const Trajectory t = Line({0, 1, 2, 3, 4, 5, 6});
  RpeOptions options;
  options.delta = 3;
  EXPECT_EQ(SelectRpePairs(t, options), (std::vector<IndexPair>{{0, 3}, {3, 6}}));
  options.all_pairs = true;
  EXPECT_EQ(SelectRpePairs(t, options),
            (std::vector<IndexPair>{{0, 3}, {1, 4}, {2, 5}, {3, 6}}));
}

TEST(RpePairs, MetersWalkThePath) {
  // Steps of 0.4 m: the path reaches 1 m at index 3 (1.2), restarts, reaches it again at 6.
  const Trajectory t = Line({0, 0.4, 0.8, 1.2, 1.6, 2.0, 2.4, 2.8});
  RpeOptions options;
  options.delta = 1.0;
  options.delta_unit = DeltaUnit::kMeters;
  EXPECT_EQ(SelectRpePairs(t, options), (std::vector<IndexPair>{{3, 6}}));
}

TEST(Rpe, PerfectEstimateHasZeroError) {
  std::mt19937 rng(51);
  Trajectory reference;
  Rigid3d pose;
  for (int i = 0; i < 30; ++i) {
    reference.world_from_cam.push_back(pose.ToMatrix());
    pose = pose * Rigid3d::Exp(testing::RandomTangent<Rigid3d>(rng, 0.2));
  }
  // A rigidly moved copy has zero RPE even without alignment.
  Trajectory estimate = reference;
  const Rigid3d offset = Rigid3d::Random(rng);
  for (auto& p : estimate.world_from_cam) p = offset.ToMatrix() * p;
  RpeOptions options;
  for (PoseRelation relation : {PoseRelation::kTranslation, PoseRelation::kRotationAngleDeg}) {
    options.relation = relation;
    const TrajectoryMetricResult r = ComputeRpe(reference, estimate, options);
    EXPECT_EQ(r.errors.size(), 29u);
    EXPECT_LT(r.stats.max, 1e-6);
  }
}

TEST(Rpe, ErrorOfOneBadStepShowsOnce) {
  const Trajectory reference = Line({0, 1, 2, 3});
  const Trajectory estimate = Line({0, 1, 2.5, 3.5});
  const TrajectoryMetricResult r = ComputeRpe(reference, estimate, RpeOptions());
  EXPECT_EQ(r.errors.size(), 3u);
  EXPECT_NEAR(r.errors[0], 0.0, 1e-15);
  EXPECT_NEAR(r.errors[1], 0.5, 1e-15);
  EXPECT_NEAR(r.errors[2], 0.0, 1e-15);
}

TEST(Rpe, InvalidOptionsAndEmptyPairsAreErrors) {
  const Trajectory t = Line({0, 1, 2});
  RpeOptions options;
  options.delta = 1.5;  // frames must be whole
  EXPECT_THROW(ComputeRpe(t, t, options), Error);
  options.delta = 10;  // more than the trajectory
  EXPECT_THROW(ComputeRpe(t, t, options), Error);
  options.delta = 0;
  EXPECT_THROW(ComputeRpe(t, t, options), Error);
  EXPECT_THROW(ComputeRpe(t, Line({0, 1}), RpeOptions()), Error);
}

}  // namespace
}  // namespace scal3r
