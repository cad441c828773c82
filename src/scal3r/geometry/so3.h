// SO(3): 3-D rotations, stored as a unit quaternion (Eigen order [x, y, z, w] in memory).
//
// Lie conventions shared by SO3d, Rigid3d and Sim3d (gtsam's): tangent vectors perturb on the right,
// X (+) d = X * Exp(d), and every optional Jacobian H is the derivative of the result's right
// perturbation with respect to the argument's right perturbation. Exp's Jacobian is the right
// Jacobian Jr(d); Log's is Jr(Log(X))^-1.
#pragma once

#include <random>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace scal3r {

class SO3d {
 public:
  static constexpr int kDim = 3;
  using Tangent = Eigen::Vector3d;
  using Jacobian = Eigen::Matrix3d;

  // The identity rotation.
  SO3d() : quaternion_(Eigen::Quaterniond::Identity()) {}
  // From any non-zero quaternion; it is normalised.
  explicit SO3d(const Eigen::Quaterniond& quaternion);
  // From a rotation matrix. The matrix is re-orthonormalised (SVD) first, so slightly
  // non-orthonormal input (e.g. six-digit text files) gives the nearest rotation.
  static SO3d FromMatrix(const Eigen::Matrix3d& rotation);
  // This exact quaternion, not normalised again (a checkpoint restoring a rotation bit for bit).
  static SO3d FromUnitQuaternionExactly(const Eigen::Quaterniond& unit_quaternion) {
    SO3d r;
    r.quaternion_ = unit_quaternion;
    return r;
  }

  const Eigen::Quaterniond& quaternion() const { return quaternion_; }
  Eigen::Matrix3d matrix() const { return quaternion_.toRotationMatrix(); }

  // Exp([w]) = rotation by |w| rad about w/|w|. H = Jr(w).
  static SO3d Exp(const Tangent& omega, Jacobian* H = nullptr);
  // Log(R) with angle in [0, pi]. H = Jr(Log(R))^-1.
  Tangent Log(Jacobian* H = nullptr) const;
  // R^-1. H = -Ad(R).
  SO3d Inverse(Jacobian* H = nullptr) const;
  // this * other. H_this = Ad(other^-1), H_other = I.
  SO3d Compose(const SO3d& other, Jacobian* H_this = nullptr, Jacobian* H_other = nullptr) const;
  // this^-1 * other. H_this = -Ad(other^-1 * this), H_other = I.
  SO3d Between(const SO3d& other, Jacobian* H_this = nullptr, Jacobian* H_other = nullptr) const;
  // Ad(R) = R: Exp(Ad(R) w) = R Exp(w) R^-1.
  Jacobian Adjoint() const { return matrix(); }
  // ad(w) = [w]x, the matrix of the Lie bracket [w, .].
  static Jacobian AdjointAlgebra(const Tangent& omega);

  // Right Jacobian Jr(w) = I - (1 - cos t)/t^2 [w]x + (t - sin t)/t^3 [w]x^2 with t = |w|.
  static Jacobian RightJacobian(const Tangent& omega);
  // Jr(w)^-1 = I + 1/2 [w]x + (1/t^2 - (1 + cos t)/(2 t sin t)) [w]x^2.
  static Jacobian RightJacobianInverse(const Tangent& omega);
  // Left Jacobian Jl(w) = Jr(-w); maps the SE(3) tangent's v to the translation in Exp.
  static Jacobian LeftJacobian(const Tangent& omega) { return RightJacobian(-omega); }

  // The skew-symmetric matrix [v]x with [v]x u = v x u.
  static Eigen::Matrix3d Hat(const Eigen::Vector3d& v);

  SO3d operator*(const SO3d& other) const { return Compose(other); }
  Eigen::Vector3d operator*(const Eigen::Vector3d& point) const { return quaternion_ * point; }

  // A rotation drawn uniformly from SO(3).
  static SO3d Random(std::mt19937& rng);

 private:
  Eigen::Quaterniond quaternion_;
};

}  // namespace scal3r
