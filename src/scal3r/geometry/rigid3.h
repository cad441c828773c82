// SE(3): rigid transforms b_from_a (p_b = R p_a + t), named a_from_b at use sites.
//
// Tangent vectors are rotation-first, [w; v] (gtsam's Pose3): Exp([w; v]) = (Exp(w), Jl(w) v), the
// full SE(3) exponential. Jacobian conventions are those of so3.h.
#pragma once

#include <random>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "scal3r/geometry/eigen_types.h"
#include "scal3r/geometry/so3.h"

namespace scal3r {

class Rigid3d {
 public:
  static constexpr int kDim = 6;
  using Tangent = Vector6d;
  using Jacobian = Matrix6d;

  Rigid3d() : translation_(Eigen::Vector3d::Zero()) {}
  Rigid3d(const SO3d& rotation, const Eigen::Vector3d& translation)
      : rotation_(rotation), translation_(translation) {}
  Rigid3d(const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation)
      : rotation_(rotation), translation_(translation) {}
  // From a 4x4 (last row ignored) or 3x4 matrix [R | t]; R is re-orthonormalised (SVD).
  static Rigid3d FromMatrix(const Eigen::Matrix4d& matrix);
  static Rigid3d FromMatrix(const Matrix3x4d& matrix);

  const SO3d& rotation() const { return rotation_; }
  const Eigen::Vector3d& translation() const { return translation_; }
  // The homogeneous 4x4 matrix [R t; 0 0 0 1].
  Eigen::Matrix4d ToMatrix() const;

  // H = Jr(xi) (6x6, rotation-first blocks).
  static Rigid3d Exp(const Tangent& xi, Jacobian* H = nullptr);
  // H = Jr(Log(T))^-1.
  Tangent Log(Jacobian* H = nullptr) const;
  // T^-1. H = -Ad(T).
  Rigid3d Inverse(Jacobian* H = nullptr) const;
  // this * other. H_this = Ad(other^-1), H_other = I.
  Rigid3d Compose(const Rigid3d& other, Jacobian* H_this = nullptr,
                  Jacobian* H_other = nullptr) const;
  // this^-1 * other. H_this = -Ad(other^-1 * this), H_other = I.
  Rigid3d Between(const Rigid3d& other, Jacobian* H_this = nullptr,
                  Jacobian* H_other = nullptr) const;
  // Ad(T) = [R 0; [t]x R  R]: Exp(Ad(T) xi) = T Exp(xi) T^-1.
  Jacobian Adjoint() const;
  // ad(xi) = [[w]x 0; [v]x [w]x].
  static Jacobian AdjointAlgebra(const Tangent& xi);
  // Jr(xi) = [Jr(w) 0; Q Jr(w)] with Q from Barfoot (7.86) evaluated at -xi.
  static Jacobian RightJacobian(const Tangent& xi);
  static Jacobian RightJacobianInverse(const Tangent& xi);

  // R p + t. H_pose (3x6) with respect to the right perturbation of T, H_point = R.
  Eigen::Vector3d TransformPoint(const Eigen::Vector3d& point,
                                 Eigen::Matrix<double, 3, 6>* H_pose = nullptr,
                                 Eigen::Matrix3d* H_point = nullptr) const;

  Rigid3d operator*(const Rigid3d& other) const { return Compose(other); }
  Eigen::Vector3d operator*(const Eigen::Vector3d& point) const {
    return rotation_ * point + translation_;
  }

  // Uniform rotation, translation with each coordinate uniform in [-translation_range, range].
  static Rigid3d Random(std::mt19937& rng, double translation_range = 2.0);

 private:
  SO3d rotation_;
  Eigen::Vector3d translation_;
};

}  // namespace scal3r
