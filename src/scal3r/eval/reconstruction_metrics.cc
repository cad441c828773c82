#include "scal3r/eval/reconstruction_metrics.h"

#include <algorithm>
#include <cmath>
#include <memory>

#include <Eigen/Eigenvalues>
#include <nanoflann.hpp>

#include "scal3r/geometry/umeyama.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

struct CloudAdaptor {
  const PointCloud3f* points;
  size_t kdtree_get_point_count() const { return points->size(); }
  float kdtree_get_pt(size_t i, size_t dim) const { return (*points)[i](static_cast<Eigen::Index>(dim)); }
  template <class Box>
  bool kdtree_get_bbox(Box&) const { return false; }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, CloudAdaptor, double>,
                                                 CloudAdaptor, 3, unsigned int>;

struct KdTree {
  explicit KdTree(const PointCloud3f& points) : adaptor{&points}, tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(10)) {
    tree.buildIndex();
  }
  // Nearest point: index and squared distance.
  std::pair<unsigned int, double> Nearest(const Eigen::Vector3f& q) const {
    unsigned int index = 0;
    double sq = 0.0;
    tree.knnSearch(q.data(), 1, &index, &sq);
    return {index, sq};
  }
  CloudAdaptor adaptor;
  Tree tree;
};

double Mean(const std::vector<double>& v) {
  double s = 0.0;
  for (const double x : v) s += x;
  return v.empty() ? 0.0 : s / static_cast<double>(v.size());
}

// NumPy's median: the mean of the two middle values for even counts.
double NumpyMedian(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const size_t n = v.size(), mid = n / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(mid), v.end());
  const double upper = v[mid];
  if (n % 2 == 1) return upper;
  return 0.5 * (*std::max_element(v.begin(), v.begin() + static_cast<long>(mid)) + upper);
}

// torch's median: the lower middle value.
double TorchMedian(std::vector<double> v) {
  SCAL3R_CHECK(!v.empty());
  const size_t k = (v.size() - 1) / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
  return v[k];
}

// One direction: for each query point the nearest reference point; distances and |n . n|.
void NearestDistances(const PointCloud3f& query, const PointCloud3f& query_normals, const KdTree& reference,
                      const PointCloud3f& reference_normals, std::vector<double>* distances, std::vector<double>* dots) {
  distances->resize(query.size());
  dots->resize(query.size());
  for (size_t i = 0; i < query.size(); ++i) {
    const auto [j, sq] = reference.Nearest(query[i]);
    (*distances)[i] = std::sqrt(sq);
    (*dots)[i] = std::abs(static_cast<double>(query_normals[i].dot(reference_normals[j])));
  }
}

}  // namespace

PointCloud3f EstimateNormals(const PointCloud3f& points, int knn) {
  SCAL3R_THROW_CHECK(knn >= 1) << "normal estimation needs knn >= 1 (got " << knn << ")";
  PointCloud3f normals(points.size(), Eigen::Vector3f::UnitZ());
  if (points.empty()) return normals;
  const KdTree tree(points);
  const size_t k = std::min(static_cast<size_t>(knn), points.size());
  std::vector<unsigned int> index(k);
  std::vector<double> sq(k);
  for (size_t i = 0; i < points.size(); ++i) {
    const size_t found = tree.tree.knnSearch(points[i].data(), k, index.data(), sq.data());
    if (found < 3) continue;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (size_t n = 0; n < found; ++n) mean += points[index[n]].cast<double>();
    mean /= static_cast<double>(found);
    Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
    for (size_t n = 0; n < found; ++n) {
      const Eigen::Vector3d d = points[index[n]].cast<double>() - mean;
      covariance += d * d.transpose();
    }
    covariance /= static_cast<double>(found);
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen;
    eigen.computeDirect(covariance);
    normals[i] = eigen.eigenvectors().col(0).normalized().cast<float>();  // smallest eigenvalue first
  }
  return normals;
}

ReconstructionMetrics ComputeReconstructionMetrics(const PointCloud3f& predicted, const PointCloud3f& ground_truth,
                                                   int normal_knn) {
  SCAL3R_THROW_CHECK(!predicted.empty()) << "reconstruction metrics: the predicted cloud is empty";
  SCAL3R_THROW_CHECK(!ground_truth.empty()) << "reconstruction metrics: the ground-truth cloud is empty";
  const PointCloud3f predicted_normals = EstimateNormals(predicted, normal_knn);
  const PointCloud3f ground_truth_normals = EstimateNormals(ground_truth, normal_knn);
  const KdTree predicted_tree(predicted), ground_truth_tree(ground_truth);
  ReconstructionMetrics m;
  m.predicted_points = predicted.size();
  m.ground_truth_points = ground_truth.size();
  std::vector<double> distances, dots;
  NearestDistances(predicted, predicted_normals, ground_truth_tree, ground_truth_normals, &distances, &dots);
  m.accuracy_mean = Mean(distances);
  m.accuracy_median = NumpyMedian(distances);
  m.nc_accuracy_mean = Mean(dots);
  m.nc_accuracy_median = NumpyMedian(dots);
  NearestDistances(ground_truth, ground_truth_normals, predicted_tree, predicted_normals, &distances, &dots);
  m.completeness_mean = Mean(distances);
  m.completeness_median = NumpyMedian(distances);
  m.nc_completeness_mean = Mean(dots);
  m.nc_completeness_median = NumpyMedian(dots);
  m.nc_mean = 0.5 * (m.nc_accuracy_mean + m.nc_completeness_mean);
  m.nc_median = 0.5 * (m.nc_accuracy_median + m.nc_completeness_median);
  return m;
}

bool IcpOptions::Check() const {
  SCAL3R_CHECK_OPTION_GT(max_correspondence_distance, 0.0);
  SCAL3R_CHECK_OPTION_GE(max_iterations, 0);
  SCAL3R_CHECK_OPTION_GE(relative_fitness, 0.0);
  SCAL3R_CHECK_OPTION_GE(relative_rmse, 0.0);
  return true;
}

IcpResult AlignIcpPointToPoint(const PointCloud3f& source, const PointCloud3f& target, const IcpOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid IcpOptions";
  SCAL3R_THROW_CHECK(!source.empty() && !target.empty()) << "ICP needs two non-empty clouds";
  const KdTree tree(target);
  const double max_sq = options.max_correspondence_distance * options.max_correspondence_distance;
  PointCloud3f moved = source;
  std::vector<std::pair<size_t, unsigned int>> pairs;
  IcpResult result;
  // Correspondences of the current cloud, with fitness and inlier RMSE (Open3D's
  // GetRegistrationResultAndCorrespondences).
  auto evaluate = [&](double* fitness, double* rmse) {
    pairs.clear();
    double error = 0.0;
    for (size_t i = 0; i < moved.size(); ++i) {
      const auto [j, sq] = tree.Nearest(moved[i]);
      if (sq <= max_sq) {
        pairs.emplace_back(i, j);
        error += sq;
      }
    }
    *fitness = static_cast<double>(pairs.size()) / static_cast<double>(moved.size());
    *rmse = pairs.empty() ? 0.0 : std::sqrt(error / static_cast<double>(pairs.size()));
  };
  evaluate(&result.fitness, &result.inlier_rmse);
  for (int it = 0; it < options.max_iterations; ++it) {
    if (pairs.size() < 3) break;
    Eigen::Matrix3Xd src(3, static_cast<Eigen::Index>(pairs.size())), dst(3, static_cast<Eigen::Index>(pairs.size()));
    for (size_t k = 0; k < pairs.size(); ++k) {
      src.col(static_cast<Eigen::Index>(k)) = moved[pairs[k].first].cast<double>();
      dst.col(static_cast<Eigen::Index>(k)) = target[pairs[k].second].cast<double>();
    }
    const Eigen::Matrix4d update = EstimateUmeyama(src, dst, false).ToMatrix();
    result.target_from_source = update * result.target_from_source;
    const Eigen::Matrix3f r = update.topLeftCorner<3, 3>().cast<float>();
    const Eigen::Vector3f t = update.topRightCorner<3, 1>().cast<float>();
    for (Eigen::Vector3f& p : moved) p = r * p + t;
    ++result.iterations;
    const double fitness = result.fitness, rmse = result.inlier_rmse;
    evaluate(&result.fitness, &result.inlier_rmse);
    if (std::abs(fitness - result.fitness) < options.relative_fitness &&
        std::abs(rmse - result.inlier_rmse) < options.relative_rmse) {
      break;
    }
  }
  return result;
}

double AlignScaleShiftInvariant(const PointCloud3f& ground_truth, PointCloud3f* predicted) {
  SCAL3R_THROW_CHECK(!ground_truth.empty() && ground_truth.size() == predicted->size())
      << "scale/shift alignment needs two clouds of equal, non-zero size (got " << ground_truth.size() << " and "
      << predicted->size() << ")";
  auto z_median = [](const PointCloud3f& c) {
    std::vector<double> z(c.size());
    for (size_t i = 0; i < c.size(); ++i) z[i] = c[i].z();
    return TorchMedian(z);
  };
  // Median distance to the per-axis median, after the z shift.
  auto spread = [](const PointCloud3f& c, double z_shift) {
    Eigen::Vector3d centre;
    for (int a = 0; a < 3; ++a) {
      std::vector<double> v(c.size());
      for (size_t i = 0; i < c.size(); ++i) v[i] = c[i](a) - (a == 2 ? z_shift : 0.0);
      centre(a) = TorchMedian(v);
    }
    std::vector<double> d(c.size());
    for (size_t i = 0; i < c.size(); ++i) {
      Eigen::Vector3d p = c[i].cast<double>();
      p.z() -= z_shift;
      d[i] = (p - centre).norm();
    }
    return TorchMedian(d);
  };
  const double gz = z_median(ground_truth), pz = z_median(*predicted);
  const double gt_scale = spread(ground_truth, gz);
  const double pred_scale = std::clamp(spread(*predicted, pz), 1e-3, 1e3);
  const double s = gt_scale / pred_scale;
  for (Eigen::Vector3f& p : *predicted) {
    Eigen::Vector3d q = p.cast<double>();
    q.z() -= pz;
    q *= s;
    q.z() += gz;
    p = q.cast<float>();
  }
  return s;
}

}  // namespace scal3r
