// Absolute and relative pose errors (APE/ATE and RPE), computed exactly as evo's evo_ape and
// evo_rpe compute them (formulas in docs/metrics.md).
#pragma once

#include <cstddef>
#include <string>
#include <utility>
#include <vector>

#include "scal3r/eval/statistics.h"
#include "scal3r/eval/trajectory_alignment.h"
#include "scal3r/io/trajectory.h"

namespace scal3r {

// Which part of the error pose is measured.
enum class PoseRelation {
  kTranslation,       // |translation of E| in the trajectory's unit (evo "translation_part")
  kRotationAngleDeg,  // rotation angle of E in degrees (evo "angle_deg")
  kRotationAngleRad,  // rotation angle of E in radians (evo "angle_rad")
};
std::string ToString(PoseRelation relation);

enum class DeltaUnit {
  kFrames,  // pairs a fixed number of poses apart
  kMeters,  // pairs a fixed travelled distance apart along the (aligned) estimate
};
// "frames"/"f" and "m"/"meters" -> unit; throws scal3r::Error otherwise.
DeltaUnit DeltaUnitFromString(const std::string& name);
std::string ToString(DeltaUnit unit);

struct ApeOptions {
  AlignmentMode alignment = AlignmentMode::kNone;
  PoseRelation relation = PoseRelation::kTranslation;

  bool Check() const { return true; }
};

struct RpeOptions {
  AlignmentMode alignment = AlignmentMode::kNone;
  PoseRelation relation = PoseRelation::kTranslation;
  // Distance between the poses of a pair, in delta_unit. > 0; a whole number for frames.
  double delta = 1.0;
  DeltaUnit delta_unit = DeltaUnit::kFrames;
  // evo's --all_pairs: every pair (i, i + delta) instead of consecutive pairs (frames only).
  bool all_pairs = false;

  bool Check() const;
};

using IndexPair = std::pair<size_t, size_t>;

struct TrajectoryMetricResult {
  std::vector<double> errors;  // one per pair, in evo's order
  ErrorStatistics stats;
  TrajectoryAlignment alignment;  // what was applied to the estimate
  std::vector<IndexPair> pairs;   // RPE only: the (i, j) index pairs into the associated poses
};

// APE on associated trajectories (same length, pose k of one belongs to pose k of the other).
//   translation: e_k = |t_ref_k - t_est'_k|;  angles: angle of rot(inv(P'_k) Q_k).
// P' is the aligned estimate. Throws scal3r::Error for unequal lengths or a failed alignment.
TrajectoryMetricResult ComputeApe(const Trajectory& reference, const Trajectory& estimate,
                                  const ApeOptions& options);

// RPE on associated trajectories: for each pair (i, j),
//   E_ij = inv(inv(Q_i) Q_j) * inv(P'_i) P'_j,
// inverses built with the transposed rotation block (evo's se3_inverse). Throws scal3r::Error
// when no pair can be formed.
TrajectoryMetricResult ComputeRpe(const Trajectory& reference, const Trajectory& estimate,
                                  const RpeOptions& options);

// evo's pair selection on `poses` (the aligned estimate):
//   frames, consecutive: ids 0, d, 2d, ...; pairs of consecutive ids.
//   frames, all pairs:   (i, i + d) for every i with i + d < n.
//   meters:              walk the positions, summing |p_k - p_(k-1)|; keep k whenever the sum
//                        reaches delta, then restart from 0; pairs of consecutive kept ids.
std::vector<IndexPair> SelectRpePairs(const Trajectory& poses, const RpeOptions& options);

}  // namespace scal3r
