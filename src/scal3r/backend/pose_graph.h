// An SE(3) pose graph: nodes are world_from_cam poses (int64 ids), factors are priors and
// relative-pose ("between") measurements with a square-root information (whitening) matrix and an
// optional Huber kernel.
//
// Two residual conventions, so that both our own online use and the standard g2o benchmarks are
// served exactly:
//  kLog (gtsam's BetweenFactor<Pose3>): e = Log(measured^-1 x_a^-1 x_b), rotation first
//       [w; v]; prior: e = Log(measured^-1 x).
//  kQuaternion (Ceres' pose_graph_3d example, g2o's data sets):
//       e = [R_a^T (p_b - p_a) - t_ab ; 2 vec(q_ab (q_a^-1 q_b)^-1)], translation first.
// Whitened residual r = W e. Cost of a factor: 1/2 |r|^2, or with Huber (gtsam semantics: one
// weight from the norm of the whole whitened vector) rho(|r|) = |r|^2/2 for |r| <= k,
// k |r| - k^2/2 beyond.
// Jacobians are taken with respect to right perturbations x <- x Exp(d), d = [w; v].
#pragma once

#include <map>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "scal3r/geometry/eigen_types.h"
#include "scal3r/geometry/rigid3.h"
#include "scal3r/util/types.h"

namespace scal3r {

enum class ResidualType { kLog, kQuaternion };

struct RobustKernel {
  enum class Type { kNone, kHuber };
  Type type = Type::kNone;
  double k = 1.345;  // Huber threshold on the whitened residual norm

  static RobustKernel None() { return {}; }
  static RobustKernel Huber(double k = 1.345) { return {Type::kHuber, k}; }
  // rho(u) for the whitened norm u, and the IRLS weight rho'(u) / u.
  double Loss(double u) const;
  double Weight(double u) const;
};

struct PoseGraphFactor {
  enum class Kind { kPrior, kBetween };
  Kind kind = Kind::kBetween;
  node_t a = 0;
  node_t b = 0;       // == a for priors
  Rigid3d measured;   // between: a_from_b (the pose of b in the frame of a); prior: world_from_a
  Matrix6d sqrt_information = Matrix6d::Identity();  // W, in the residual's own ordering
  ResidualType residual = ResidualType::kLog;
  RobustKernel robust;

  // Whitening for diagonal sigmas given in gtsam order [s_r x3, s_t x3] (kLog residuals).
  static Matrix6d SqrtInformationFromSigmas(const Vector6d& sigmas_rot_first);
};

// Residual and Jacobians (6x6 each, columns [w; v]) of one factor at x_a, x_b (x_b unused for
// priors). `e` is the unwhitened error.
void EvaluateFactorError(const PoseGraphFactor& factor, const Rigid3d& x_a, const Rigid3d& x_b,
                         Vector6d* e, Matrix6d* J_a, Matrix6d* J_b);

// The factor's cost at the given poses: 1/2 |W e|^2 or the Huber loss of |W e|.
double FactorCost(const PoseGraphFactor& factor, const Rigid3d& x_a, const Rigid3d& x_b);

class PoseGraph {
 public:
  // Adds (or replaces the value of) a node.
  void SetNode(node_t id, const Rigid3d& world_from_cam) { nodes_[id] = world_from_cam; }
  bool HasNode(node_t id) const { return nodes_.count(id) > 0; }
  const Rigid3d& node(node_t id) const { return nodes_.at(id); }
  const std::map<node_t, Rigid3d>& nodes() const { return nodes_; }
  std::map<node_t, Rigid3d>& mutable_nodes() { return nodes_; }

  // Adds a factor; throws scal3r::Error if it refers to a missing node.
  void AddFactor(const PoseGraphFactor& factor);
  const std::vector<PoseGraphFactor>& factors() const { return factors_; }

  // Sum of FactorCost over all factors at the current node values.
  double Cost() const;

 private:
  std::map<node_t, Rigid3d> nodes_;
  std::vector<PoseGraphFactor> factors_;
};

}  // namespace scal3r
