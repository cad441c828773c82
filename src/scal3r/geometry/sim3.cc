#include "scal3r/geometry/sim3.h"

#include <cmath>

#include <unsupported/Eigen/MatrixFunctions>

#include "scal3r/geometry/rotation.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

// integral_0^1 exp(tau A) dtau, as the top-right block of exp([A I; 0 0]).
template <int N>
Eigen::Matrix<double, N, N> IntegralOfExp(const Eigen::Matrix<double, N, N>& A) {
  Eigen::Matrix<double, 2 * N, 2 * N> block = Eigen::Matrix<double, 2 * N, 2 * N>::Zero();
  block.template topLeftCorner<N, N>() = A;
  block.template topRightCorner<N, N>().setIdentity();
  const Eigen::Matrix<double, 2 * N, 2 * N> e = block.exp();
  return e.template topRightCorner<N, N>();
}

// W(w, lambda) = integral_0^1 e^(lambda tau) Exp(tau w) dtau: maps v to the translation of Exp.
Eigen::Matrix3d TranslationJacobian(const Eigen::Vector3d& omega, double lambda) {
  const Eigen::Matrix3d A = SO3d::Hat(omega) + lambda * Eigen::Matrix3d::Identity();
  return IntegralOfExp<3>(A);
}

}  // namespace

Sim3d::Sim3d(double scale, const SO3d& rotation, const Eigen::Vector3d& translation)
    : scale_(scale), rotation_(rotation), translation_(translation) {
  SCAL3R_THROW_CHECK(std::isfinite(scale) && scale > 0.0)
      << "Sim3 scale must be a positive finite number (got " << scale << ")";
}

Sim3d Sim3d::FromMatrix(const Eigen::Matrix4d& matrix) {
  const Eigen::Matrix3d sR = matrix.topLeftCorner<3, 3>();
  const double det = sR.determinant();
  SCAL3R_THROW_CHECK(det > 0.0) << "Sim3 matrix has a non-positive determinant (" << det << ")";
  const double scale = std::cbrt(det);
  return Sim3d(scale, SO3d::FromMatrix(sR / scale), matrix.topRightCorner<3, 1>());
}

Eigen::Matrix4d Sim3d::ToMatrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = scale_ * rotation_.matrix();
  m.topRightCorner<3, 1>() = translation_;
  return m;
}

Sim3d Sim3d::Exp(const Tangent& xi, Jacobian* H) {
  const Eigen::Vector3d omega = xi.head<3>();
  const Eigen::Vector3d v = xi.segment<3>(3);
  const double lambda = xi(6);
  if (H != nullptr) *H = RightJacobian(xi);
  return Sim3d(std::exp(lambda), SO3d::Exp(omega), TranslationJacobian(omega, lambda) * v);
}

Sim3d::Tangent Sim3d::Log(Jacobian* H) const {
  const Eigen::Vector3d omega = rotation_.Log();
  const double lambda = std::log(scale_);
  Tangent xi;
  xi << omega, TranslationJacobian(omega, lambda).lu().solve(translation_), lambda;
  if (H != nullptr) *H = RightJacobian(xi).inverse();
  return xi;
}

Sim3d Sim3d::Inverse(Jacobian* H) const {
  if (H != nullptr) *H = -Adjoint();
  const SO3d rotation_inv = rotation_.Inverse();
  return Sim3d(1.0 / scale_, rotation_inv, -(rotation_inv * translation_) / scale_);
}

Sim3d Sim3d::Compose(const Sim3d& other, Jacobian* H_this, Jacobian* H_other) const {
  if (H_this != nullptr) *H_this = other.Inverse().Adjoint();
  if (H_other != nullptr) H_other->setIdentity();
  return Sim3d(scale_ * other.scale_, rotation_ * other.rotation_,
               scale_ * (rotation_ * other.translation_) + translation_);
}

Sim3d Sim3d::Between(const Sim3d& other, Jacobian* H_this, Jacobian* H_other) const {
  const Sim3d result = Inverse().Compose(other);
  if (H_this != nullptr) *H_this = -result.Inverse().Adjoint();
  if (H_other != nullptr) H_other->setIdentity();
  return result;
}

Sim3d::Jacobian Sim3d::Adjoint() const {
  const Eigen::Matrix3d R = rotation_.matrix();
  Jacobian ad = Jacobian::Zero();
  ad.topLeftCorner<3, 3>() = R;
  ad.block<3, 3>(3, 0) = SO3d::Hat(translation_) * R;
  ad.block<3, 3>(3, 3) = scale_ * R;
  ad.block<3, 1>(3, 6) = -translation_;
  ad(6, 6) = 1.0;
  return ad;
}

Sim3d::Jacobian Sim3d::AdjointAlgebra(const Tangent& xi) {
  const Eigen::Matrix3d W = SO3d::Hat(xi.head<3>());
  Jacobian ad = Jacobian::Zero();
  ad.topLeftCorner<3, 3>() = W;
  ad.block<3, 3>(3, 0) = SO3d::Hat(xi.segment<3>(3));
  ad.block<3, 3>(3, 3) = W + xi(6) * Eigen::Matrix3d::Identity();
  ad.block<3, 1>(3, 6) = -xi.segment<3>(3);
  return ad;
}

Sim3d::Jacobian Sim3d::RightJacobian(const Tangent& xi) {
  return IntegralOfExp<7>(-AdjointAlgebra(xi));
}

Sim3d Sim3d::Random(std::mt19937& rng, double translation_range) {
  std::uniform_real_distribution<double> uniform(-translation_range, translation_range);
  std::uniform_real_distribution<double> log_scale(-1.0, 1.0);
  const SO3d rotation = SO3d::Random(rng);
  const Eigen::Vector3d translation(uniform(rng), uniform(rng), uniform(rng));
  return Sim3d(std::exp(log_scale(rng)), rotation, translation);
}

}  // namespace scal3r
