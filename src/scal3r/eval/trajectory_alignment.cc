#include "scal3r/eval/trajectory_alignment.h"

#include "scal3r/geometry/umeyama.h"
#include "scal3r/util/logging.h"

namespace scal3r {

AlignmentMode AlignmentModeFromString(const std::string& name) {
  if (name == "none") return AlignmentMode::kNone;
  if (name == "se3") return AlignmentMode::kSE3;
  if (name == "sim3") return AlignmentMode::kSim3;
  SCAL3R_THROW() << "unknown alignment '" << name << "' (expected none, se3 or sim3)";
}

std::string ToString(AlignmentMode mode) {
  switch (mode) {
    case AlignmentMode::kNone:
      return "none";
    case AlignmentMode::kSE3:
      return "se3";
    case AlignmentMode::kSim3:
      return "sim3";
  }
  return "unknown";
}

TrajectoryAlignment AlignTrajectory(const Trajectory& reference, const Trajectory& estimate,
                                    AlignmentMode mode) {
  SCAL3R_THROW_CHECK(reference.size() == estimate.size())
      << "alignment needs associated trajectories of equal length (reference has "
      << reference.size() << " poses, estimate " << estimate.size() << ")";
  TrajectoryAlignment alignment;
  alignment.mode = mode;
  if (mode == AlignmentMode::kNone) return alignment;
  alignment.ref_from_est =
      EstimateUmeyama(estimate.Positions(), reference.Positions(), mode == AlignmentMode::kSim3);
  return alignment;
}

Trajectory ApplyAlignment(const Trajectory& estimate, const Sim3d& ref_from_est) {
  const Eigen::Matrix3d R = ref_from_est.rotation().matrix();
  const double s = ref_from_est.scale();
  const Eigen::Vector3d t = ref_from_est.translation();
  Trajectory aligned = estimate;
  for (Eigen::Matrix4d& pose : aligned.world_from_cam) {
    const Eigen::Vector3d position = s * pose.topRightCorner<3, 1>();
    pose.topLeftCorner<3, 3>() = (R * pose.topLeftCorner<3, 3>()).eval();
    pose.topRightCorner<3, 1>() = R * position + t;
  }
  return aligned;
}

}  // namespace scal3r
