#include "scal3r/eval/trajectory_evaluation.h"

#include "scal3r/util/logging.h"

namespace scal3r {

bool TrajectoryEvaluationOptions::Check() const {
  if (metric == TrajectoryMetric::kApe && !ape.Check()) return false;
  if (metric == TrajectoryMetric::kRpe && !rpe.Check()) return false;
  return association.Check();
}

TrajectoryEvaluation EvaluateTrajectories(const Trajectory& reference, const Trajectory& estimate,
                                          const TrajectoryEvaluationOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid TrajectoryEvaluationOptions";
  TrajectoryEvaluation evaluation;
  evaluation.num_reference_poses = reference.size();
  evaluation.num_estimate_poses = estimate.size();
  const Trajectory* ref = &reference;
  const Trajectory* est = &estimate;
  AssociationResult associated;
  if (options.format != TrajectoryFormat::kKitti) {
    associated = AssociateTrajectories(reference, estimate, options.association);
    evaluation.num_associated = associated.reference.size();
    evaluation.max_associated = associated.max_possible;
    ref = &associated.reference;
    est = &associated.estimate;
  }
  evaluation.result = options.metric == TrajectoryMetric::kApe
                          ? ComputeApe(*ref, *est, options.ape)
                          : ComputeRpe(*ref, *est, options.rpe);
  return evaluation;
}

TrajectoryEvaluation EvaluateTrajectoryFiles(const std::filesystem::path& reference_path,
                                             const std::filesystem::path& estimate_path,
                                             const TrajectoryEvaluationOptions& options) {
  const Trajectory reference = ReadTrajectory(reference_path, options.format);
  const Trajectory estimate =
      ReadTrajectory(estimate_path, options.format == TrajectoryFormat::kEuroc
                                        ? TrajectoryFormat::kTum
                                        : options.format);
  return EvaluateTrajectories(reference, estimate, options);
}

}  // namespace scal3r
