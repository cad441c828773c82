#include "scal3r/backend/pose_graph.h"

#include <cmath>

#include "scal3r/util/logging.h"

namespace scal3r {

double RobustKernel::Loss(double u) const {
  if (type == Type::kHuber && u > k) return k * u - 0.5 * k * k;
  return 0.5 * u * u;
}

double RobustKernel::Weight(double u) const {
  if (type == Type::kHuber && u > k) return k / u;
  return 1.0;
}

Matrix6d PoseGraphFactor::SqrtInformationFromSigmas(const Vector6d& sigmas) {
  Matrix6d W = Matrix6d::Zero();
  for (int i = 0; i < 6; ++i) {
    SCAL3R_THROW_CHECK(sigmas(i) > 0.0 && std::isfinite(sigmas(i)))
        << "noise sigma " << i << " must be positive (got " << sigmas(i) << ")";
    W(i, i) = 1.0 / sigmas(i);
  }
  return W;
}

void EvaluateFactorError(const PoseGraphFactor& f, const Rigid3d& x_a, const Rigid3d& x_b,
                         Vector6d* e, Matrix6d* J_a, Matrix6d* J_b) {
  if (f.kind == PoseGraphFactor::Kind::kPrior) {
    // e = Log(measured^-1 x_a); J = Jr^-1(e).
    Matrix6d H;
    *e = f.measured.Between(x_a).Log(J_a != nullptr ? &H : nullptr);
    if (J_a != nullptr) *J_a = H;
    if (J_b != nullptr) J_b->setZero();
    return;
  }
  if (f.residual == ResidualType::kLog) {
    // h = x_a^-1 x_b; E = measured^-1 h; e = Log(E).
    Matrix6d H_a, H_b, H_log;
    const Rigid3d h = x_a.Between(x_b, &H_a, &H_b);
    const Rigid3d E = f.measured.Between(h);  // Jacobian of E w.r.t. h's right perturbation is I
    *e = E.Log(&H_log);
    if (J_a != nullptr) *J_a = H_log * H_a;
    if (J_b != nullptr) *J_b = H_log * H_b;
    return;
  }
  // Quaternion residual (Ceres pose_graph_3d), translation first.
  const Eigen::Matrix3d R_a = x_a.rotation().matrix();
  const Eigen::Matrix3d R_b = x_b.rotation().matrix();
  const Eigen::Vector3d d = x_b.translation() - x_a.translation();
  const Eigen::Vector3d d_in_a = R_a.transpose() * d;
  const Eigen::Quaterniond q_rel = x_a.rotation().quaternion().conjugate() * x_b.rotation().quaternion();
  const Eigen::Quaterniond E = f.measured.rotation().quaternion() * q_rel.conjugate();
  e->head<3>() = d_in_a - f.measured.translation();
  e->tail<3>() = 2.0 * E.vec();
  if (J_a == nullptr && J_b == nullptr) return;
  // d(2 vec(E Exp(phi)))/d phi = w I + [v]x at phi = 0.
  const Eigen::Matrix3d M = E.w() * Eigen::Matrix3d::Identity() + SO3d::Hat(E.vec());
  const Eigen::Matrix3d R_rel = R_a.transpose() * R_b;
  if (J_a != nullptr) {
    J_a->setZero();
    J_a->block<3, 3>(0, 0) = SO3d::Hat(d_in_a);         // position error vs rotation of a
    J_a->block<3, 3>(0, 3) = -Eigen::Matrix3d::Identity();  // vs translation of a (p += R dv)
    J_a->block<3, 3>(3, 0) = M;                          // rotation error vs rotation of a
  }
  if (J_b != nullptr) {
    J_b->setZero();
    J_b->block<3, 3>(0, 3) = R_rel;
    J_b->block<3, 3>(3, 0) = -M * R_rel;
  }
}

double FactorCost(const PoseGraphFactor& factor, const Rigid3d& x_a, const Rigid3d& x_b) {
  Vector6d e;
  EvaluateFactorError(factor, x_a, x_b, &e, nullptr, nullptr);
  return factor.robust.Loss((factor.sqrt_information * e).norm());
}

void PoseGraph::AddFactor(const PoseGraphFactor& factor) {
  SCAL3R_THROW_CHECK(HasNode(factor.a) && HasNode(factor.b))
      << "factor between " << factor.a << " and " << factor.b << " refers to a missing node";
  factors_.push_back(factor);
}

double PoseGraph::Cost() const {
  double cost = 0.0;
  for (const PoseGraphFactor& f : factors_) cost += FactorCost(f, node(f.a), node(f.b));
  return cost;
}

}  // namespace scal3r
