#include "scal3r/io/trajectory.h"

#include "scal3r/util/logging.h"

namespace scal3r {

Eigen::Matrix3Xd Trajectory::Positions() const {
  Eigen::Matrix3Xd positions(3, static_cast<Eigen::Index>(size()));
  for (size_t i = 0; i < size(); ++i) positions.col(static_cast<Eigen::Index>(i)) = position(i);
  return positions;
}

Trajectory Trajectory::Subset(const std::vector<size_t>& indices) const {
  Trajectory subset;
  subset.world_from_cam.reserve(indices.size());
  if (has_timestamps()) subset.timestamps_s.reserve(indices.size());
  for (const size_t i : indices) {
    SCAL3R_CHECK(i < size()) << "index " << i << " out of range " << size();
    subset.world_from_cam.push_back(world_from_cam[i]);
    if (has_timestamps()) subset.timestamps_s.push_back(timestamps_s[i]);
  }
  return subset;
}

}  // namespace scal3r
