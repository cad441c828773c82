// Point-cloud reconstruction metrics as CUT3R's eval/mv_recon computes them on 7-Scenes (the
// Spann3R / NICE-SLAM definitions), with the alignment it applies before them:
//
//   accuracy      for every predicted point the distance to its nearest ground-truth point;
//   completeness  for every ground-truth point the distance to its nearest predicted point;
//                 mean and median (NumPy's: the mean of the two middle values) of each;
//   normal consistency  |n_gt . n_pred| over the same nearest-neighbour pairs, in the accuracy
//                 direction (nc1) and the completeness direction (nc2); nc = (nc1 + nc2) / 2 for
//                 the mean and for the median.
//
// Normals are Open3D's estimate_normals() default: the eigenvector of the smallest eigenvalue of
// the covariance of the 30 nearest neighbours (the point included), not oriented (the metric takes
// |dot|). No voxel downsampling, no thresholds. Nearest neighbours: nanoflann, exact.
#pragma once

#include <vector>

#include <Eigen/Core>

namespace scal3r {

using PointCloud3f = std::vector<Eigen::Vector3f>;

struct ReconstructionMetrics {
  double accuracy_mean = 0.0, accuracy_median = 0.0;
  double completeness_mean = 0.0, completeness_median = 0.0;
  double nc_accuracy_mean = 0.0, nc_accuracy_median = 0.0;          // nc1
  double nc_completeness_mean = 0.0, nc_completeness_median = 0.0;  // nc2
  double nc_mean = 0.0, nc_median = 0.0;                            // (nc1 + nc2) / 2
  size_t predicted_points = 0, ground_truth_points = 0;
};

// Unit normals as Open3D's EstimateNormals with KDTreeSearchParamKNN(knn); a point with fewer than
// 3 neighbours gets (0, 0, 1) as there.
PointCloud3f EstimateNormals(const PointCloud3f& points, int knn = 30);

// Throws scal3r::Error when either cloud is empty.
ReconstructionMetrics ComputeReconstructionMetrics(const PointCloud3f& predicted, const PointCloud3f& ground_truth,
                                                   int normal_knn = 30);

struct IcpOptions {
  double max_correspondence_distance = 0.1;  // CUT3R's threshold on 7-Scenes (metres)
  int max_iterations = 30;                   // Open3D's ICPConvergenceCriteria defaults
  double relative_fitness = 1e-6;
  double relative_rmse = 1e-6;

  bool Check() const;
};

struct IcpResult {
  Eigen::Matrix4d target_from_source = Eigen::Matrix4d::Identity();
  double fitness = 0.0;      // inlier correspondences / source points
  double inlier_rmse = 0.0;  // RMSE of the inlier distances
  int iterations = 0;
};

// Open3D's registration_icp with TransformationEstimationPointToPoint (rigid, no scale) from the
// identity: correspondences = each transformed source point's nearest target point within the
// distance; the update is the Umeyama SE(3) of the correspondences; it stops after max_iterations
// or when fitness and RMSE both change by less than their tolerances.
IcpResult AlignIcpPointToPoint(const PointCloud3f& source, const PointCloud3f& target, const IcpOptions& options = {});

// CUT3R's Regr3D_t_ScaleShiftInv on clouds in the first camera's frame, in place on `predicted`:
// subtract the z medians (gz of the ground truth, pz of the prediction), scale the prediction by
// s = median |g - median(g)| / median |p - median(p)| (per-axis medians; s's denominator clipped to
// [1e-3, 1e3]), add gz back to the prediction's z. Medians are torch's (the lower middle value).
// Returns s. Throws scal3r::Error for empty or differently sized clouds.
double AlignScaleShiftInvariant(const PointCloud3f& ground_truth, PointCloud3f* predicted);

}  // namespace scal3r
