#include "scal3r/geometry/rotation.h"

#include <cmath>

#include <Eigen/SVD>

#include "scal3r/util/logging.h"

namespace scal3r {

Eigen::Quaterniond QuaternionFromXyzw(double x, double y, double z, double w) {
  return Eigen::Quaterniond(w, x, y, z);
}

Eigen::Quaterniond QuaternionFromWxyz(double w, double x, double y, double z) {
  return Eigen::Quaterniond(w, x, y, z);
}

Eigen::Vector4d QuaternionToXyzw(const Eigen::Quaterniond& q) {
  return Eigen::Vector4d(q.x(), q.y(), q.z(), q.w());
}

Eigen::Vector4d QuaternionToWxyz(const Eigen::Quaterniond& q) {
  return Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
}

Eigen::Matrix3d RotationMatrixFromQuaternion(const Eigen::Quaterniond& q) {
  const double norm_sq = q.squaredNorm();
  SCAL3R_THROW_CHECK(std::isfinite(norm_sq) && norm_sq > 1e-20)
      << "quaternion (w=" << q.w() << ", x=" << q.x() << ", y=" << q.y() << ", z=" << q.z()
      << ") cannot be normalised";
  return q.normalized().toRotationMatrix();
}

Eigen::Matrix3d RotationFrom6d(const Eigen::Matrix<double, 6, 1>& ab) {
  const Eigen::Vector3d a = ab.head<3>();
  const Eigen::Vector3d b = ab.tail<3>();
  const Eigen::Vector3d x = a.normalized();
  const Eigen::Vector3d z = x.cross(b).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x.transpose();
  R.row(1) = y.transpose();
  R.row(2) = z.transpose();
  return R;
}

Eigen::Matrix3d OrthonormalizeRotation(const Eigen::Matrix3d& matrix) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(matrix, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0) S(2, 2) = -1.0;
  return svd.matrixU() * S * svd.matrixV().transpose();
}

Eigen::Quaterniond QuaternionFromMatrixLikeScipy(const Eigen::Matrix3d& m) {
  const double trace = m.trace();
  // Candidates in SciPy's order: m00, m11, m22, trace; the first maximum wins.
  const double decision[4] = {m(0, 0), m(1, 1), m(2, 2), trace};
  int choice = 0;
  for (int k = 1; k < 4; ++k) {
    if (decision[k] > decision[choice]) choice = k;
  }
  double q[4];  // x, y, z, w
  if (choice != 3) {
    const int i = choice;
    const int j = (i + 1) % 3;
    const int k = (j + 1) % 3;
    q[i] = 1.0 - trace + 2.0 * m(i, i);
    q[j] = m(j, i) + m(i, j);
    q[k] = m(k, i) + m(i, k);
    q[3] = m(k, j) - m(j, k);
  } else {
    q[0] = m(2, 1) - m(1, 2);
    q[1] = m(0, 2) - m(2, 0);
    q[2] = m(1, 0) - m(0, 1);
    q[3] = 1.0 + trace;
  }
  const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  return Eigen::Quaterniond(q[3] / norm, q[0] / norm, q[1] / norm, q[2] / norm);
}

double RotationAngleRad(const Eigen::Matrix3d& matrix) {
  const Eigen::Quaterniond q = QuaternionFromMatrixLikeScipy(matrix);
  return 2.0 * std::atan2(q.vec().norm(), std::abs(q.w()));
}

}  // namespace scal3r
