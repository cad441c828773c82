#include "scal3r/geometry/rigid3.h"

#include <cmath>

#include "scal3r/geometry/rotation.h"

namespace scal3r {
namespace {

constexpr double kSmallAngle = 1e-4;

// Barfoot, "State Estimation for Robotics" (7.86): the off-diagonal block of the left Jacobian of
// SE(3) for xi = [phi; rho] (rotation phi, translation rho):
//   Q = 1/2 P + (t - sin t)/t^3 (F P + P F + F P F)
//     + (t^2 + 2 cos t - 2)/(2 t^4) (F F P + P F F - 3 F P F)
//     + (2 t - 3 sin t + t cos t)/(2 t^5) (F P F F + F F P F),  F = [phi]x, P = [rho]x, t = |phi|.
Eigen::Matrix3d LeftJacobianQ(const Eigen::Vector3d& phi, const Eigen::Vector3d& rho) {
  const Eigen::Matrix3d F = SO3d::Hat(phi);
  const Eigen::Matrix3d P = SO3d::Hat(rho);
  const double t_sq = phi.squaredNorm();
  double a, b, c;
  if (t_sq < kSmallAngle * kSmallAngle) {
    a = 1.0 / 6.0 - t_sq / 120.0;
    b = 1.0 / 24.0 - t_sq / 720.0;
    c = 1.0 / 120.0 - t_sq / 2520.0;
  } else {
    const double t = std::sqrt(t_sq);
    const double s = std::sin(t);
    const double co = std::cos(t);
    a = (t - s) / (t_sq * t);
    b = (t_sq + 2.0 * co - 2.0) / (2.0 * t_sq * t_sq);
    c = (2.0 * t - 3.0 * s + t * co) / (2.0 * t_sq * t_sq * t);
  }
  const Eigen::Matrix3d FP = F * P;
  const Eigen::Matrix3d PF = P * F;
  const Eigen::Matrix3d FPF = FP * F;
  return 0.5 * P + a * (FP + PF + FPF) + b * (F * FP + PF * F - 3.0 * FPF) +
         c * (FPF * F + F * FPF);
}

}  // namespace

Rigid3d Rigid3d::FromMatrix(const Eigen::Matrix4d& matrix) {
  return FromMatrix(Matrix3x4d(matrix.topRows<3>()));
}

Rigid3d Rigid3d::FromMatrix(const Matrix3x4d& matrix) {
  return Rigid3d(SO3d::FromMatrix(matrix.leftCols<3>()), matrix.col(3));
}

Eigen::Matrix4d Rigid3d::ToMatrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = rotation_.matrix();
  m.topRightCorner<3, 1>() = translation_;
  return m;
}

Rigid3d Rigid3d::Exp(const Tangent& xi, Jacobian* H) {
  const Eigen::Vector3d omega = xi.head<3>();
  const Eigen::Vector3d v = xi.tail<3>();
  if (H != nullptr) *H = RightJacobian(xi);
  return Rigid3d(SO3d::Exp(omega), SO3d::LeftJacobian(omega) * v);
}

Rigid3d::Tangent Rigid3d::Log(Jacobian* H) const {
  const Eigen::Vector3d omega = rotation_.Log();
  // Jl(w)^-1 = Jr(-w)^-1.
  Tangent xi;
  xi << omega, SO3d::RightJacobianInverse(-omega) * translation_;
  if (H != nullptr) *H = RightJacobianInverse(xi);
  return xi;
}

Rigid3d Rigid3d::Inverse(Jacobian* H) const {
  if (H != nullptr) *H = -Adjoint();
  const SO3d rotation_inv = rotation_.Inverse();
  return Rigid3d(rotation_inv, -(rotation_inv * translation_));
}

Rigid3d Rigid3d::Compose(const Rigid3d& other, Jacobian* H_this, Jacobian* H_other) const {
  if (H_this != nullptr) *H_this = other.Inverse().Adjoint();
  if (H_other != nullptr) H_other->setIdentity();
  return Rigid3d(rotation_ * other.rotation_, rotation_ * other.translation_ + translation_);
}

Rigid3d Rigid3d::Between(const Rigid3d& other, Jacobian* H_this, Jacobian* H_other) const {
  const Rigid3d result = Inverse().Compose(other);
  if (H_this != nullptr) *H_this = -result.Inverse().Adjoint();
  if (H_other != nullptr) H_other->setIdentity();
  return result;
}

Rigid3d::Jacobian Rigid3d::Adjoint() const {
  const Eigen::Matrix3d R = rotation_.matrix();
  Jacobian ad = Jacobian::Zero();
  ad.topLeftCorner<3, 3>() = R;
  ad.bottomLeftCorner<3, 3>() = SO3d::Hat(translation_) * R;
  ad.bottomRightCorner<3, 3>() = R;
  return ad;
}

Rigid3d::Jacobian Rigid3d::AdjointAlgebra(const Tangent& xi) {
  Jacobian ad = Jacobian::Zero();
  const Eigen::Matrix3d W = SO3d::Hat(xi.head<3>());
  ad.topLeftCorner<3, 3>() = W;
  ad.bottomLeftCorner<3, 3>() = SO3d::Hat(xi.tail<3>());
  ad.bottomRightCorner<3, 3>() = W;
  return ad;
}

Rigid3d::Jacobian Rigid3d::RightJacobian(const Tangent& xi) {
  // Jr(xi) = Jl(-xi).
  const Eigen::Matrix3d J = SO3d::RightJacobian(xi.head<3>());
  Jacobian result = Jacobian::Zero();
  result.topLeftCorner<3, 3>() = J;
  result.bottomRightCorner<3, 3>() = J;
  result.bottomLeftCorner<3, 3>() = LeftJacobianQ(-xi.head<3>(), -xi.tail<3>());
  return result;
}

Rigid3d::Jacobian Rigid3d::RightJacobianInverse(const Tangent& xi) {
  const Eigen::Matrix3d J_inv = SO3d::RightJacobianInverse(xi.head<3>());
  const Eigen::Matrix3d Q = LeftJacobianQ(-xi.head<3>(), -xi.tail<3>());
  Jacobian result = Jacobian::Zero();
  result.topLeftCorner<3, 3>() = J_inv;
  result.bottomRightCorner<3, 3>() = J_inv;
  result.bottomLeftCorner<3, 3>() = -J_inv * Q * J_inv;
  return result;
}

Eigen::Vector3d Rigid3d::TransformPoint(const Eigen::Vector3d& point,
                                        Eigen::Matrix<double, 3, 6>* H_pose,
                                        Eigen::Matrix3d* H_point) const {
  const Eigen::Matrix3d R = rotation_.matrix();
  if (H_pose != nullptr) {
    // d/d[w; v] of R Exp(w) p + R v + t  at zero.
    H_pose->leftCols<3>() = -R * SO3d::Hat(point);
    H_pose->rightCols<3>() = R;
  }
  if (H_point != nullptr) *H_point = R;
  return R * point + translation_;
}

Rigid3d Rigid3d::Random(std::mt19937& rng, double translation_range) {
  std::uniform_real_distribution<double> uniform(-translation_range, translation_range);
  const SO3d rotation = SO3d::Random(rng);
  const Eigen::Vector3d translation(uniform(rng), uniform(rng), uniform(rng));
  return Rigid3d(rotation, translation);
}

}  // namespace scal3r
