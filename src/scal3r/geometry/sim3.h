// Sim(3): similarity transforms b_from_a with p_b = s R p_a + t, s > 0.
//
// Tangent vectors are [w; v; lambda] (rotation, translation, log-scale), so that the first six
// entries line up with Rigid3d's. Exp([w; v; lambda]) = exp of the 4x4 matrix
// [[w]x + lambda I, v; 0, 0]. Jacobian conventions are those of so3.h. Sim(3) is not on a hot path
// of the system (alignment, scale-drift loops), so Exp/Log Jacobians are evaluated through block
// matrix exponentials (exact to rounding) rather than long closed forms.
#pragma once

#include <random>

#include <Eigen/Core>

#include "scal3r/geometry/eigen_types.h"
#include "scal3r/geometry/rigid3.h"
#include "scal3r/geometry/so3.h"

namespace scal3r {

class Sim3d {
 public:
  static constexpr int kDim = 7;
  using Tangent = Vector7d;
  using Jacobian = Matrix7d;

  Sim3d() : scale_(1.0), translation_(Eigen::Vector3d::Zero()) {}
  // Throws scal3r::Error when scale is not a positive finite number.
  Sim3d(double scale, const SO3d& rotation, const Eigen::Vector3d& translation);
  explicit Sim3d(const Rigid3d& rigid)
      : scale_(1.0), rotation_(rigid.rotation()), translation_(rigid.translation()) {}
  // From a 4x4 matrix [s R t; 0 0 0 1]: s = cbrt(det(sR)), R re-orthonormalised.
  static Sim3d FromMatrix(const Eigen::Matrix4d& matrix);

  double scale() const { return scale_; }
  const SO3d& rotation() const { return rotation_; }
  const Eigen::Vector3d& translation() const { return translation_; }
  Eigen::Matrix4d ToMatrix() const;
  // The rigid part (R, t), dropping the scale.
  Rigid3d ToRigid() const { return Rigid3d(rotation_, translation_); }

  static Sim3d Exp(const Tangent& xi, Jacobian* H = nullptr);
  Tangent Log(Jacobian* H = nullptr) const;
  Sim3d Inverse(Jacobian* H = nullptr) const;
  Sim3d Compose(const Sim3d& other, Jacobian* H_this = nullptr, Jacobian* H_other = nullptr) const;
  Sim3d Between(const Sim3d& other, Jacobian* H_this = nullptr, Jacobian* H_other = nullptr) const;
  // Ad(T) = [R 0 0; [t]x R  s R  -t; 0 0 1].
  Jacobian Adjoint() const;
  // ad(xi) = [[w]x 0 0; [v]x  [w]x + lambda I  -v; 0 0 0].
  static Jacobian AdjointAlgebra(const Tangent& xi);
  // Jr(xi) = integral_0^1 exp(-tau ad(xi)) dtau.
  static Jacobian RightJacobian(const Tangent& xi);

  Sim3d operator*(const Sim3d& other) const { return Compose(other); }
  Eigen::Vector3d operator*(const Eigen::Vector3d& point) const {
    return scale_ * (rotation_ * point) + translation_;
  }

  // Uniform rotation, translation in [-translation_range, range]^3, log-scale in [-1, 1].
  static Sim3d Random(std::mt19937& rng, double translation_range = 2.0);

 private:
  double scale_;
  SO3d rotation_;
  Eigen::Vector3d translation_;
};

}  // namespace scal3r
