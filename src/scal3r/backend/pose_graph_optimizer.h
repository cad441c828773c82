// Levenberg-Marquardt on a PoseGraph (or on a subset of its nodes), with a sparse Cholesky
// (CHOLMOD supernodal) for large problems and a dense one for small windows. Robust factors are
// handled by iteratively reweighted least squares with gtsam's Huber semantics.
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

#include "scal3r/backend/pose_graph.h"

namespace scal3r {

struct PoseGraphOptimizerOptions {
  // Iteration limit. >= 1.
  int max_iterations = 100;
  // Stop when a successful step changes the cost by less than this fraction. >= 0.
  double function_tolerance = 1e-10;
  // Stop when the largest gradient entry is below this. >= 0.
  double gradient_tolerance = 1e-12;
  // Stop when |step| < parameter_tolerance * (|x| + parameter_tolerance). >= 0.
  double parameter_tolerance = 1e-12;
  // Initial LM damping relative to the diagonal of J^T J (Ceres' 1 / initial trust region). > 0.
  double initial_lambda = 1e-4;
  // Problems with at most this many variable nodes use dense Cholesky. >= 0.
  int dense_max_nodes = 60;
  // Threads for the linearisation and the cost of large problems (>= 2048 factors: two fixed
  // parts, the second on a helper thread when this is >= 2). The result is the same for any
  // value. >= 1.
  int num_threads = 2;
  // Outlier rejection after convergence: factors (not priors) whose whitened residual norm is
  // above this are left out and the problem is solved again from there, up to rejection_rounds
  // times (until no factor is above). 0: off (the reference: Huber only). >= 0.
  double reject_above = 0.0;
  int rejection_rounds = 2;  // >= 0

  bool Check() const;
};

struct PoseGraphOptimizerSummary {
  double initial_cost = 0.0;  // sum of factor costs (1/2 |r|^2 or Huber) before
  double final_cost = 0.0;    // ... after
  int iterations = 0;         // linear solves (accepted and rejected steps)
  int successful_steps = 0;
  int rejected_factors = 0;   // left out by the outlier rejection (reject_above)
  bool converged = false;     // a tolerance was met (not the iteration limit)
  double seconds = 0.0;
  // Where the seconds went: the pattern, its symbolic analysis and the per-factor offsets
  // (once per solve); linearisation and assembly of the normal equations; damping, numeric
  // factorisation and solve; retraction and the cost of a trial step.
  double setup_s = 0.0, linearize_s = 0.0, factorize_s = 0.0, evaluate_s = 0.0;
  // The cost before the first iteration and after each one (a rejected step repeats the cost).
  std::vector<double> cost_history;
  std::string message;
};

class PoseGraphOptimizer {
 public:
  explicit PoseGraphOptimizer(const PoseGraphOptimizerOptions& options);

  // Optimizes every node of `graph` except those in `fixed`, in place.
  PoseGraphOptimizerSummary Optimize(PoseGraph* graph, const std::set<node_t>& fixed) const;

  // Optimizes the poses of `variables` in `values`; every other node that `factors` touch is held
  // fixed. Factors must refer to nodes present in `values`.
  PoseGraphOptimizerSummary Optimize(std::map<node_t, Rigid3d>* values,
                                     const std::vector<const PoseGraphFactor*>& factors,
                                     const std::vector<node_t>& variables) const;

 private:
  PoseGraphOptimizerOptions options_;
};

}  // namespace scal3r
