// Evaluates an estimated trajectory file against a reference file: read, associate by timestamp
// (TUM / EuRoC), align and compute APE or RPE. This is what `scal3r eval` runs; it is here so that
// other tools (benchmarks, `scal3r run`) score trajectories the same way.
#pragma once

#include <filesystem>
#include <optional>

#include "scal3r/eval/trajectory_metrics.h"
#include "scal3r/io/association.h"
#include "scal3r/io/trajectory_io.h"

namespace scal3r {

enum class TrajectoryMetric { kApe, kRpe };

struct TrajectoryEvaluationOptions {
  TrajectoryMetric metric = TrajectoryMetric::kApe;
  // kitti: both files KITTI, poses paired by line (equal counts required);
  // tum: both TUM, associated by timestamp;
  // euroc: reference is an EuRoC ground-truth CSV, estimate TUM (evo's euroc mode).
  TrajectoryFormat format = TrajectoryFormat::kTum;
  ApeOptions ape;                  // used when metric == kApe
  RpeOptions rpe;                  // used when metric == kRpe
  AssociationOptions association;  // used for tum and euroc

  bool Check() const;
};

struct TrajectoryEvaluation {
  TrajectoryMetricResult result;
  size_t num_reference_poses = 0;  // as loaded
  size_t num_estimate_poses = 0;   // as loaded
  // Set for tum / euroc: how many poses were matched out of how many possible.
  std::optional<size_t> num_associated;
  std::optional<size_t> max_associated;
};

// Throws scal3r::Error (naming the file and line) for unreadable or malformed files, and for
// trajectories that cannot be evaluated (no matching stamps, unequal KITTI lengths, degenerate
// alignment, no RPE pairs).
TrajectoryEvaluation EvaluateTrajectoryFiles(const std::filesystem::path& reference_path,
                                             const std::filesystem::path& estimate_path,
                                             const TrajectoryEvaluationOptions& options);

// The same on trajectories already in memory (timestamps are needed unless format is kitti).
TrajectoryEvaluation EvaluateTrajectories(const Trajectory& reference, const Trajectory& estimate,
                                          const TrajectoryEvaluationOptions& options);

}  // namespace scal3r
