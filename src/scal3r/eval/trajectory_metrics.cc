#include "scal3r/eval/trajectory_metrics.h"

#include <cmath>

#include "scal3r/geometry/rotation.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

// evo's lie.se3_inverse: [R^T, -R^T t] with the rotation block merely transposed.
Eigen::Matrix4d InverseByTranspose(const Eigen::Matrix4d& pose) {
  Eigen::Matrix4d inverse = Eigen::Matrix4d::Identity();
  const Eigen::Matrix3d R_t = pose.topLeftCorner<3, 3>().transpose();
  inverse.topLeftCorner<3, 3>() = R_t;
  inverse.topRightCorner<3, 1>() = -R_t * pose.topRightCorner<3, 1>();
  return inverse;
}

// evo's lie.relative_se3(a, b) = inv(a) b.
Eigen::Matrix4d Relative(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  return InverseByTranspose(a) * b;
}

double PoseError(const Eigen::Matrix4d& E, PoseRelation relation) {
  switch (relation) {
    case PoseRelation::kTranslation:
      return E.topRightCorner<3, 1>().norm();
    case PoseRelation::kRotationAngleDeg:
      return RadToDeg(RotationAngleRad(E.topLeftCorner<3, 3>()));
    case PoseRelation::kRotationAngleRad:
      return RotationAngleRad(E.topLeftCorner<3, 3>());
  }
  return 0.0;
}

void CheckAssociated(const Trajectory& reference, const Trajectory& estimate) {
  SCAL3R_THROW_CHECK(reference.size() == estimate.size())
      << "trajectories must have the same number of poses (reference " << reference.size()
      << ", estimate " << estimate.size() << ")";
  SCAL3R_THROW_CHECK(!reference.empty()) << "trajectories are empty";
}

}  // namespace

std::string ToString(PoseRelation relation) {
  switch (relation) {
    case PoseRelation::kTranslation:
      return "translation part";
    case PoseRelation::kRotationAngleDeg:
      return "rotation angle";
    case PoseRelation::kRotationAngleRad:
      return "rotation angle (rad)";
  }
  return "unknown";
}

DeltaUnit DeltaUnitFromString(const std::string& name) {
  if (name == "frames" || name == "f") return DeltaUnit::kFrames;
  if (name == "m" || name == "meters") return DeltaUnit::kMeters;
  SCAL3R_THROW() << "unknown delta unit '" << name << "' (expected frames or m)";
}

std::string ToString(DeltaUnit unit) { return unit == DeltaUnit::kFrames ? "frames" : "m"; }

bool RpeOptions::Check() const {
  SCAL3R_CHECK_OPTION_GT(delta, 0.0);
  if (delta_unit == DeltaUnit::kFrames) {
    SCAL3R_CHECK_OPTION_OP(std::floor(delta), ==, delta);
  } else if (all_pairs) {
    spdlog::error("invalid option: all_pairs is only supported with delta_unit frames");
    return false;
  }
  return true;
}

std::vector<IndexPair> SelectRpePairs(const Trajectory& poses, const RpeOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid RpeOptions";
  std::vector<IndexPair> pairs;
  const size_t n = poses.size();
  std::vector<size_t> ids;
  if (options.delta_unit == DeltaUnit::kFrames) {
    const size_t delta = static_cast<size_t>(options.delta);
    if (options.all_pairs) {
      for (size_t i = 0; i + delta < n; ++i) pairs.emplace_back(i, i + delta);
      return pairs;
    }
    for (size_t i = 0; i < n; i += delta) ids.push_back(i);
  } else {
    double path = 0.0;
    for (size_t i = 0; i < n; ++i) {
      if (i > 0) path += (poses.position(i) - poses.position(i - 1)).norm();
      if (path >= options.delta) {
        ids.push_back(i);
        path = 0.0;
      }
    }
  }
  for (size_t k = 1; k < ids.size(); ++k) pairs.emplace_back(ids[k - 1], ids[k]);
  return pairs;
}

TrajectoryMetricResult ComputeApe(const Trajectory& reference, const Trajectory& estimate,
                                  const ApeOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid ApeOptions";
  CheckAssociated(reference, estimate);
  TrajectoryMetricResult result;
  result.alignment = AlignTrajectory(reference, estimate, options.alignment);
  const Trajectory aligned = ApplyAlignment(estimate, result.alignment.ref_from_est);
  result.errors.reserve(reference.size());
  for (size_t k = 0; k < reference.size(); ++k) {
    if (options.relation == PoseRelation::kTranslation) {
      result.errors.push_back((aligned.position(k) - reference.position(k)).norm());
    } else {
      const Eigen::Matrix4d E = Relative(aligned.world_from_cam[k], reference.world_from_cam[k]);
      result.errors.push_back(PoseError(E, options.relation));
    }
  }
  result.stats = ComputeErrorStatistics(result.errors);
  return result;
}

TrajectoryMetricResult ComputeRpe(const Trajectory& reference, const Trajectory& estimate,
                                  const RpeOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid RpeOptions";
  CheckAssociated(reference, estimate);
  TrajectoryMetricResult result;
  result.alignment = AlignTrajectory(reference, estimate, options.alignment);
  const Trajectory aligned = ApplyAlignment(estimate, result.alignment.ref_from_est);
  result.pairs = SelectRpePairs(aligned, options);
  SCAL3R_THROW_CHECK(!result.pairs.empty())
      << "delta = " << options.delta << " (" << ToString(options.delta_unit)
      << ") produced no pose pairs among " << aligned.size() << " poses; try a smaller delta";
  result.errors.reserve(result.pairs.size());
  for (const auto& [i, j] : result.pairs) {
    const Eigen::Matrix4d Q_rel = Relative(reference.world_from_cam[i], reference.world_from_cam[j]);
    const Eigen::Matrix4d P_rel = Relative(aligned.world_from_cam[i], aligned.world_from_cam[j]);
    result.errors.push_back(PoseError(Relative(Q_rel, P_rel), options.relation));
  }
  result.stats = ComputeErrorStatistics(result.errors);
  return result;
}

}  // namespace scal3r
