// Alignment of an estimated trajectory onto a reference, as evo's -a / -as options do it.
#pragma once

#include <string>

#include "scal3r/geometry/sim3.h"
#include "scal3r/io/trajectory.h"

namespace scal3r {

enum class AlignmentMode {
  kNone,  // use the estimate as it is
  kSE3,   // rotation and translation (evo -a)
  kSim3,  // rotation, translation and scale (evo -as)
};

// "none", "se3", "sim3" -> mode; throws scal3r::Error naming the value otherwise.
AlignmentMode AlignmentModeFromString(const std::string& name);
std::string ToString(AlignmentMode mode);

struct TrajectoryAlignment {
  AlignmentMode mode = AlignmentMode::kNone;
  // ref_from_est: maps estimate positions into the reference frame; identity for kNone, scale 1
  // for kSE3.
  Sim3d ref_from_est;
};

// Umeyama (geometry/umeyama.h) of all estimate positions onto the reference positions of the same
// index. Both trajectories must already be associated (same length). Throws scal3r::Error for
// mismatched lengths or degenerate positions.
TrajectoryAlignment AlignTrajectory(const Trajectory& reference, const Trajectory& estimate,
                                    AlignmentMode mode);

// Applies ref_from_est = (s, R, t) to every pose as evo does: positions p' = s R p + t, rotation
// blocks R' = R R_est (plain matrix products, nothing re-orthonormalised).
Trajectory ApplyAlignment(const Trajectory& estimate, const Sim3d& ref_from_est);

}  // namespace scal3r
