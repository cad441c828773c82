#include "scal3r/geometry/umeyama.h"

#include <limits>

#include <Eigen/SVD>

#include "scal3r/util/logging.h"

namespace scal3r {

Sim3d EstimateUmeyama(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, bool with_scale) {
  SCAL3R_THROW_CHECK(src.cols() == dst.cols())
      << "Umeyama alignment needs as many source as target points (got " << src.cols() << " and "
      << dst.cols() << ")";
  SCAL3R_THROW_CHECK(src.cols() >= 2)
      << "Umeyama alignment needs at least 2 point pairs (got " << src.cols() << ")";
  const double n = static_cast<double>(src.cols());
  const Eigen::Vector3d mean_src = src.rowwise().mean();
  const Eigen::Vector3d mean_dst = dst.rowwise().mean();
  const Eigen::Matrix3Xd src_centered = src.colwise() - mean_src;
  const Eigen::Matrix3Xd dst_centered = dst.colwise() - mean_dst;
  const double sigma_sq_src = src_centered.colwise().squaredNorm().sum() / n;
  const Eigen::Matrix3d cov = dst_centered * src_centered.transpose() / n;

  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  // Rank as numpy's matrix_rank: singular values above max(sv) * 3 * eps.
  const Eigen::Vector3d sv = svd.singularValues();
  const double tol = sv(0) * 3.0 * std::numeric_limits<double>::epsilon();
  int rank = 0;
  for (int i = 0; i < 3; ++i) rank += sv(i) > tol ? 1 : 0;
  SCAL3R_THROW_CHECK(rank >= 2) << "degenerate covariance rank " << rank
                                << ", Umeyama alignment is not possible (positions are collinear "
                                   "or identical)";

  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0.0) S(2, 2) = -1.0;
  const Eigen::Matrix3d R = svd.matrixU() * S * svd.matrixV().transpose();
  const double scale = with_scale ? (sv.asDiagonal() * S).trace() / sigma_sq_src : 1.0;
  const Eigen::Vector3d t = mean_dst - scale * R * mean_src;
  return Sim3d(scale, SO3d(Eigen::Quaterniond(R)), t);
}

}  // namespace scal3r
