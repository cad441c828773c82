// A trajectory: a sequence of camera (or body) poses with optional timestamps.
#pragma once

#include <cstddef>
#include <vector>

#include <Eigen/Core>

namespace scal3r {

struct Trajectory {
  // Timestamps in seconds, one per pose, or empty for formats without them (KITTI). Kept as the
  // double seconds evo reads, so that association decisions at the threshold match evo's exactly.
  std::vector<double> timestamps_s;
  // [4, 4] world_from_cam poses (camera-to-world, p_world = R p_cam + t), kept exactly as read:
  // rotation blocks are not re-orthonormalised, because evo does not do it either and the
  // difference is visible in the metrics of files with six significant digits.
  std::vector<Eigen::Matrix4d> world_from_cam;

  size_t size() const { return world_from_cam.size(); }
  bool empty() const { return world_from_cam.empty(); }
  bool has_timestamps() const { return !timestamps_s.empty(); }
  // Camera centre of pose i in world coordinates.
  Eigen::Vector3d position(size_t i) const { return world_from_cam[i].topRightCorner<3, 1>(); }
  // 3xN matrix of all positions.
  Eigen::Matrix3Xd Positions() const;
  // The poses at `indices`, in that order (indices may repeat), with their timestamps.
  Trajectory Subset(const std::vector<size_t>& indices) const;
};

}  // namespace scal3r
