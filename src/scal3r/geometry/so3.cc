#include "scal3r/geometry/so3.h"

#include <cmath>

#include "scal3r/geometry/rotation.h"

namespace scal3r {
namespace {

// Below this angle the closed forms are replaced by their Taylor series.
constexpr double kSmallAngle = 1e-5;

}  // namespace

SO3d::SO3d(const Eigen::Quaterniond& quaternion) : quaternion_(quaternion.normalized()) {}

SO3d SO3d::FromMatrix(const Eigen::Matrix3d& rotation) {
  return SO3d(Eigen::Quaterniond(OrthonormalizeRotation(rotation)));
}

Eigen::Matrix3d SO3d::Hat(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return m;
}

SO3d::Jacobian SO3d::AdjointAlgebra(const Tangent& omega) { return Hat(omega); }

SO3d SO3d::Exp(const Tangent& omega, Jacobian* H) {
  const double theta_sq = omega.squaredNorm();
  const double theta = std::sqrt(theta_sq);
  double real;
  double imag_factor;  // sin(theta / 2) / theta
  if (theta < kSmallAngle) {
    real = 1.0 - theta_sq / 8.0;
    imag_factor = 0.5 - theta_sq / 48.0;
  } else {
    real = std::cos(0.5 * theta);
    imag_factor = std::sin(0.5 * theta) / theta;
  }
  const Eigen::Vector3d imag = imag_factor * omega;
  if (H != nullptr) *H = RightJacobian(omega);
  return SO3d(Eigen::Quaterniond(real, imag.x(), imag.y(), imag.z()));
}

SO3d::Tangent SO3d::Log(Jacobian* H) const {
  // Use the hemisphere with w >= 0 so that the angle is in [0, pi].
  Eigen::Quaterniond q = quaternion_;
  if (q.w() < 0.0) q.coeffs() = -q.coeffs();
  const Eigen::Vector3d imag = q.vec();
  const double imag_norm = imag.norm();
  Tangent omega;
  if (imag_norm < kSmallAngle) {
    // theta = 2 atan(|v| / w) ~ 2 |v| / w (1 - |v|^2 / (3 w^2)).
    const double w = q.w();
    omega = (2.0 / w) * (1.0 - imag_norm * imag_norm / (3.0 * w * w)) * imag;
  } else {
    const double theta = 2.0 * std::atan2(imag_norm, q.w());
    omega = (theta / imag_norm) * imag;
  }
  if (H != nullptr) *H = RightJacobianInverse(omega);
  return omega;
}

SO3d SO3d::Inverse(Jacobian* H) const {
  if (H != nullptr) *H = -Adjoint();
  return SO3d(quaternion_.conjugate());
}

SO3d SO3d::Compose(const SO3d& other, Jacobian* H_this, Jacobian* H_other) const {
  if (H_this != nullptr) *H_this = other.matrix().transpose();
  if (H_other != nullptr) H_other->setIdentity();
  return SO3d(quaternion_ * other.quaternion_);
}

SO3d SO3d::Between(const SO3d& other, Jacobian* H_this, Jacobian* H_other) const {
  const SO3d result(quaternion_.conjugate() * other.quaternion_);
  if (H_this != nullptr) *H_this = -result.matrix().transpose();
  if (H_other != nullptr) H_other->setIdentity();
  return result;
}

SO3d::Jacobian SO3d::RightJacobian(const Tangent& omega) {
  const double theta_sq = omega.squaredNorm();
  const Eigen::Matrix3d W = Hat(omega);
  if (theta_sq < kSmallAngle * kSmallAngle) {
    return Eigen::Matrix3d::Identity() - 0.5 * W + (1.0 / 6.0) * W * W;
  }
  const double theta = std::sqrt(theta_sq);
  const double a = (1.0 - std::cos(theta)) / theta_sq;
  const double b = (theta - std::sin(theta)) / (theta_sq * theta);
  return Eigen::Matrix3d::Identity() - a * W + b * W * W;
}

SO3d::Jacobian SO3d::RightJacobianInverse(const Tangent& omega) {
  const double theta_sq = omega.squaredNorm();
  const Eigen::Matrix3d W = Hat(omega);
  if (theta_sq < kSmallAngle * kSmallAngle) {
    return Eigen::Matrix3d::Identity() + 0.5 * W + (1.0 / 12.0) * W * W;
  }
  const double theta = std::sqrt(theta_sq);
  // (1 + cos t) / sin t = cot(t / 2), written so that it stays finite at t = pi.
  const double c =
      1.0 / theta_sq - std::cos(0.5 * theta) / (2.0 * theta * std::sin(0.5 * theta));
  return Eigen::Matrix3d::Identity() + 0.5 * W + c * W * W;
}

SO3d SO3d::Random(std::mt19937& rng) {
  // Shoemake's uniform random unit quaternion.
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double u1 = uniform(rng);
  const double u2 = 2.0 * M_PI * uniform(rng);
  const double u3 = 2.0 * M_PI * uniform(rng);
  const double a = std::sqrt(1.0 - u1);
  const double b = std::sqrt(u1);
  return SO3d(Eigen::Quaterniond(b * std::cos(u3), a * std::sin(u2), a * std::cos(u2),
                                 b * std::sin(u3)));
}

}  // namespace scal3r
