#include "scal3r/eval/trajectory_alignment.h"

#include <random>

#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

using testing::EigenNear;
using testing::LieGroupNear;

Trajectory RandomWalk(std::mt19937& rng, size_t n) {
  Trajectory t;
  Rigid3d pose;
  for (size_t i = 0; i < n; ++i) {
    t.world_from_cam.push_back(pose.ToMatrix());
    pose = pose * Rigid3d::Exp(testing::RandomTangent<Rigid3d>(rng, 0.3));
  }
  return t;
}

TEST(TrajectoryAlignment, RecoversAppliedSimilarity) {
  std::mt19937 rng(41);
  const Trajectory reference = RandomWalk(rng, 100);
  const Sim3d est_from_ref = Sim3d::Random(rng);
  const Trajectory estimate = ApplyAlignment(reference, est_from_ref);
  const TrajectoryAlignment sim3 = AlignTrajectory(reference, estimate, AlignmentMode::kSim3);
  EXPECT_THAT(sim3.ref_from_est, LieGroupNear(est_from_ref.Inverse(), 1e-9));
  const Trajectory aligned = ApplyAlignment(estimate, sim3.ref_from_est);
  for (size_t i = 0; i < reference.size(); ++i) {
    EXPECT_THAT(aligned.world_from_cam[i], EigenNear(reference.world_from_cam[i], 1e-9));
  }
  // SE(3) alignment keeps the scale at one.
  EXPECT_EQ(AlignTrajectory(reference, estimate, AlignmentMode::kSE3).ref_from_est.scale(), 1.0);
  // No alignment is the identity.
  EXPECT_THAT(AlignTrajectory(reference, estimate, AlignmentMode::kNone).ref_from_est,
              LieGroupNear(Sim3d(), 0.0));
}

TEST(TrajectoryAlignment, AppliesRotationToRawBlocks) {
  Trajectory t;
  Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
  pose(1, 1) = 0.99999994;  // not orthonormal, as in KITTI files
  pose.topRightCorner<3, 1>() = Eigen::Vector3d(1, 0, 0);
  t.world_from_cam.push_back(pose);
  const Sim3d T(2.0, SO3d::Exp(Eigen::Vector3d(0, 0, M_PI / 2)), Eigen::Vector3d(0, 0, 1));
  const Trajectory aligned = ApplyAlignment(t, T);
  EXPECT_THAT(Eigen::Matrix3d(aligned.world_from_cam[0].topLeftCorner<3, 3>()),
              EigenNear(Eigen::Matrix3d(T.rotation().matrix() * pose.topLeftCorner<3, 3>()), 0.0));
  EXPECT_THAT(aligned.position(0), EigenNear(Eigen::Vector3d(0, 2, 1), 1e-15));
}

TEST(TrajectoryAlignment, ModeNamesAndErrors) {
  EXPECT_EQ(AlignmentModeFromString("sim3"), AlignmentMode::kSim3);
  EXPECT_EQ(ToString(AlignmentMode::kSE3), "se3");
  EXPECT_THROW(AlignmentModeFromString("sim2"), Error);
  Trajectory a, b;
  a.world_from_cam.resize(3, Eigen::Matrix4d::Identity());
  b.world_from_cam.resize(4, Eigen::Matrix4d::Identity());
  EXPECT_THROW(AlignTrajectory(a, b, AlignmentMode::kSE3), Error);
}

}  // namespace
}  // namespace scal3r
