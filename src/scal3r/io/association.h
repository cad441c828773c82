// Timestamp association of two trajectories, as evo's sync.associate_trajectories does it.
#pragma once

#include <cstddef>
#include <vector>

#include "scal3r/io/trajectory.h"

namespace scal3r {

struct AssociationOptions {
  // Largest accepted |t_ref - (t_est + offset_s)| in seconds. Must be >= 0.
  double max_diff_s = 0.01;
  // Added to every estimate timestamp before matching (evo's --t_offset), in seconds. Finite.
  double offset_s = 0.0;

  bool Check() const;
};

struct AssociationResult {
  // The matched poses, pair k = (reference.world_from_cam[k], estimate.world_from_cam[k]), in the
  // order of the shorter input. The estimate's timestamps include offset_s.
  Trajectory reference;
  Trajectory estimate;
  // Indices of the matched poses in the inputs; the longer side may repeat an index.
  std::vector<size_t> reference_indices;
  std::vector<size_t> estimate_indices;
  // Size of the shorter input: how many pairs there could have been.
  size_t max_possible = 0;
};

// For every stamp of the shorter trajectory (the estimate when both are equally long), the nearest
// stamp of the longer one (the first in file order on ties) is taken, and the pair is kept if the
// two are at most max_diff_s apart. Throws scal3r::Error if either trajectory has no timestamps,
// the options are invalid, or no pair matches.
AssociationResult AssociateTrajectories(const Trajectory& reference, const Trajectory& estimate,
                                        const AssociationOptions& options);

}  // namespace scal3r
