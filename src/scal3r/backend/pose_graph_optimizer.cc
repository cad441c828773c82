#include "scal3r/backend/pose_graph_optimizer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

#include <Eigen/CholmodSupport>
#include <Eigen/Dense>
#include <Eigen/Sparse>

#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {
namespace {

using SparseMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;

struct Problem {
  std::map<node_t, Rigid3d>* values;
  const std::vector<const PoseGraphFactor*>* factors;
  std::unordered_map<node_t, int> index;  // variable node -> block index
  int num_vars = 0;
};

double Cost(const Problem& p) {
  double cost = 0.0;
  for (const PoseGraphFactor* f : *p.factors) cost += FactorCost(*f, p.values->at(f->a), p.values->at(f->b));
  return cost;
}

// Calls add(i, j, block) for the lower-triangular blocks (i >= j) of J^T W J and accumulates the
// gradient J^T W r into g.
template <typename AddBlock>
void Linearize(const Problem& p, Eigen::VectorXd* g, AddBlock&& add) {
  g->setZero(6 * p.num_vars);
  for (const PoseGraphFactor* f : *p.factors) {
    const auto ia = p.index.find(f->a);
    const auto ib = f->kind == PoseGraphFactor::Kind::kPrior ? p.index.end() : p.index.find(f->b);
    const int a = ia == p.index.end() ? -1 : ia->second;
    const int b = ib == p.index.end() ? -1 : ib->second;
    if (a < 0 && b < 0) continue;
    Vector6d e;
    Matrix6d J_a, J_b;
    EvaluateFactorError(*f, p.values->at(f->a), p.values->at(f->b), &e, &J_a, &J_b);
    const Vector6d r = f->sqrt_information * e;
    const double w = f->robust.Weight(r.norm());
    const Matrix6d A = f->sqrt_information * J_a;
    const Matrix6d B = f->sqrt_information * J_b;
    if (a >= 0) {
      add(a, a, Matrix6d(w * A.transpose() * A));
      g->segment<6>(6 * a) += w * A.transpose() * r;
    }
    if (b >= 0) {
      add(b, b, Matrix6d(w * B.transpose() * B));
      g->segment<6>(6 * b) += w * B.transpose() * r;
    }
    if (a >= 0 && b >= 0) {
      if (a > b) {
        add(a, b, Matrix6d(w * A.transpose() * B));
      } else if (b > a) {
        add(b, a, Matrix6d(w * B.transpose() * A));
      } else {
        // Both ends the same node: the cross terms land on the diagonal block.
        add(a, a, Matrix6d(w * (A.transpose() * B + B.transpose() * A)));
      }
    }
  }
}

void Retract(Problem* p, const Eigen::VectorXd& delta) {
  for (const auto& [id, i] : p->index) {
    Rigid3d& x = p->values->at(id);
    x = x.Compose(Rigid3d::Exp(delta.segment<6>(6 * i)));
  }
}

// Normal equations in a reusable sparse structure, solved with CHOLMOD.
class SparseSolver {
 public:
  explicit SparseSolver(const Problem& p) {
    // Pattern: diagonal blocks and the lower blocks of every factor.
    std::vector<Eigen::Triplet<double>> triplets;
    const auto add = [&](int i, int j) {
      for (int r = 0; r < 6; ++r) {
        for (int c = 0; c < 6; ++c) {
          if (i == j && c > r) continue;
          triplets.emplace_back(6 * i + r, 6 * j + c, 0.0);
        }
      }
    };
    for (int i = 0; i < p.num_vars; ++i) add(i, i);
    for (const PoseGraphFactor* f : *p.factors) {
      if (f->kind == PoseGraphFactor::Kind::kPrior) continue;
      const auto ia = p.index.find(f->a), ib = p.index.find(f->b);
      if (ia == p.index.end() || ib == p.index.end() || ia->second == ib->second) continue;
      add(std::max(ia->second, ib->second), std::min(ia->second, ib->second));
    }
    H_.resize(6 * p.num_vars, 6 * p.num_vars);
    H_.setFromTriplets(triplets.begin(), triplets.end());
    H_.makeCompressed();
    FindDiagonal();
    solver_.analyzePattern(H_);
  }

  void Build(const Problem& p, Eigen::VectorXd* g) {
    std::fill(H_.valuePtr(), H_.valuePtr() + H_.nonZeros(), 0.0);
    Linearize(p, g, [&](int i, int j, const Matrix6d& block) {
      for (int c = 0; c < 6; ++c) {
        const int col = 6 * j + c;
        // Rows of this column inside block row i: find the first with binary search.
        const int* rows = H_.innerIndexPtr() + H_.outerIndexPtr()[col];
        const int count = H_.outerIndexPtr()[col + 1] - H_.outerIndexPtr()[col];
        const int first_row = i == j ? 6 * i + c : 6 * i;
        const int k = static_cast<int>(std::lower_bound(rows, rows + count, first_row) - rows);
        double* values = H_.valuePtr() + H_.outerIndexPtr()[col] + k;
        for (int r = i == j ? c : 0; r < 6; ++r) *values++ += block(r, c);
      }
    });
    diagonal_ = H_.diagonal();
  }

  // Pointers to the diagonal entries of H_ (found once; the pattern never changes).
  void FindDiagonal() {
    diagonal_index_.resize(H_.cols());
    for (int col = 0; col < H_.cols(); ++col) {
      const int* rows = H_.innerIndexPtr() + H_.outerIndexPtr()[col];
      const int count = H_.outerIndexPtr()[col + 1] - H_.outerIndexPtr()[col];
      diagonal_index_[col] = H_.outerIndexPtr()[col] +
                             static_cast<int>(std::lower_bound(rows, rows + count, col) - rows);
    }
  }

  // Solves (H + lambda diag(H)) x = -g; false if the factorisation fails.
  bool Solve(double lambda, const Eigen::VectorXd& g, Eigen::VectorXd* x) {
    // Damp in place and restore afterwards (no copy of the matrix).
    double* values = H_.valuePtr();
    for (int k = 0; k < H_.cols(); ++k) {
      values[diagonal_index_[k]] = diagonal_(k) + lambda * std::clamp(diagonal_(k), 1e-6, 1e32);
    }
    solver_.factorize(H_);
    const bool ok = solver_.info() == Eigen::Success;
    if (ok) *x = -solver_.solve(g);
    for (int k = 0; k < H_.cols(); ++k) values[diagonal_index_[k]] = diagonal_(k);
    return ok && solver_.info() == Eigen::Success && x->allFinite();
  }

  // delta^T H delta with H symmetric (stored lower).
  double Quadratic(const Eigen::VectorXd& d) const {
    return d.dot(H_.selfadjointView<Eigen::Lower>() * d);
  }

 private:
  SparseMatrix H_;
  Eigen::VectorXd diagonal_;
  std::vector<int> diagonal_index_;
  Eigen::CholmodSupernodalLLT<SparseMatrix, Eigen::Lower> solver_;
};

class DenseSolver {
 public:
  explicit DenseSolver(const Problem& p) : H_(6 * p.num_vars, 6 * p.num_vars) {}
  void Build(const Problem& p, Eigen::VectorXd* g) {
    H_.setZero();
    Linearize(p, g, [&](int i, int j, const Matrix6d& block) {
      H_.block<6, 6>(6 * i, 6 * j) += block;
    });
    H_.triangularView<Eigen::StrictlyUpper>() = H_.transpose();
  }
  bool Solve(double lambda, const Eigen::VectorXd& g, Eigen::VectorXd* x) {
    Eigen::MatrixXd damped = H_;
    for (int k = 0; k < damped.rows(); ++k) damped(k, k) += lambda * std::clamp(H_(k, k), 1e-6, 1e32);
    const Eigen::LLT<Eigen::MatrixXd> llt(damped);
    if (llt.info() != Eigen::Success) return false;
    *x = -llt.solve(g);
    return x->allFinite();
  }
  double Quadratic(const Eigen::VectorXd& d) const { return d.dot(H_ * d); }

 private:
  Eigen::MatrixXd H_;
};

template <typename Solver>
PoseGraphOptimizerSummary RunLm(Problem* p, Solver* solver, const PoseGraphOptimizerOptions& o,
                                PoseGraphOptimizerSummary summary) {
  double cost = summary.initial_cost;
  double lambda = o.initial_lambda;
  double nu = 2.0;
  Eigen::VectorXd g, delta;
  bool rebuild = true;
  std::map<node_t, Rigid3d> backup;
  summary.message = "iteration limit reached";
  for (int iter = 0; iter < o.max_iterations; ++iter) {
    if (rebuild) {
      solver->Build(*p, &g);
      if (g.size() == 0 || g.cwiseAbs().maxCoeff() <= o.gradient_tolerance) {
        summary.converged = true;
        summary.message = "gradient tolerance reached";
        break;
      }
    }
    ++summary.iterations;
    if (!solver->Solve(lambda, g, &delta)) {
      lambda *= nu;
      nu *= 2.0;
      rebuild = false;
      continue;
    }
    double x_norm = 0.0;
    for (const auto& [id, i] : p->index) {
      (void)i;
      x_norm += p->values->at(id).translation().squaredNorm();
    }
    x_norm = std::sqrt(x_norm);
    if (delta.norm() <= o.parameter_tolerance * (x_norm + o.parameter_tolerance)) {
      summary.converged = true;
      summary.message = "parameter tolerance reached";
      break;
    }
    // Predicted decrease of the (reweighted) quadratic model.
    const double predicted = -(g.dot(delta) + 0.5 * solver->Quadratic(delta));
    backup.clear();
    for (const auto& [id, i] : p->index) {
      (void)i;
      backup.emplace(id, p->values->at(id));
    }
    Retract(p, delta);
    const double new_cost = Cost(*p);
    const double actual = cost - new_cost;
    if (std::isfinite(new_cost) && actual > 0.0) {
      ++summary.successful_steps;
      const double rho = predicted > 0.0 ? actual / predicted : 1.0;
      lambda *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3));
      lambda = std::max(lambda, 1e-12);
      nu = 2.0;
      const double relative = actual / std::max(cost, std::numeric_limits<double>::min());
      cost = new_cost;
      rebuild = true;
      if (relative <= o.function_tolerance) {
        summary.converged = true;
        summary.message = "function tolerance reached";
        break;
      }
    } else {
      for (const auto& [id, x] : backup) p->values->at(id) = x;
      lambda *= nu;
      nu *= 2.0;
      rebuild = false;
      if (lambda > 1e32) {
        summary.converged = true;
        summary.message = "no further decrease possible";
        break;
      }
    }
  }
  summary.final_cost = cost;
  return summary;
}

}  // namespace

bool PoseGraphOptimizerOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(max_iterations, 1);
  SCAL3R_CHECK_OPTION_GE(function_tolerance, 0.0);
  SCAL3R_CHECK_OPTION_GE(gradient_tolerance, 0.0);
  SCAL3R_CHECK_OPTION_GE(parameter_tolerance, 0.0);
  SCAL3R_CHECK_OPTION_GT(initial_lambda, 0.0);
  SCAL3R_CHECK_OPTION_GE(dense_max_nodes, 0);
  return true;
}

PoseGraphOptimizer::PoseGraphOptimizer(const PoseGraphOptimizerOptions& options) : options_(options) {
  SCAL3R_THROW_CHECK(options_.Check()) << "invalid PoseGraphOptimizerOptions";
}

PoseGraphOptimizerSummary PoseGraphOptimizer::Optimize(PoseGraph* graph,
                                                       const std::set<node_t>& fixed) const {
  std::vector<const PoseGraphFactor*> factors;
  factors.reserve(graph->factors().size());
  for (const PoseGraphFactor& f : graph->factors()) factors.push_back(&f);
  std::vector<node_t> variables;
  for (const auto& [id, x] : graph->nodes()) {
    (void)x;
    if (fixed.count(id) == 0) variables.push_back(id);
  }
  return Optimize(&graph->mutable_nodes(), factors, variables);
}

PoseGraphOptimizerSummary PoseGraphOptimizer::Optimize(
    std::map<node_t, Rigid3d>* values, const std::vector<const PoseGraphFactor*>& factors,
    const std::vector<node_t>& variables) const {
  const Timer timer;
  Problem p;
  p.values = values;
  p.factors = &factors;
  for (const node_t id : variables) {
    SCAL3R_THROW_CHECK(values->count(id) > 0) << "variable node " << id << " has no value";
    if (p.index.emplace(id, p.num_vars).second) ++p.num_vars;
  }
  for (const PoseGraphFactor* f : factors) {
    SCAL3R_THROW_CHECK(values->count(f->a) > 0 && values->count(f->b) > 0)
        << "factor between " << f->a << " and " << f->b << " refers to a node without a value";
  }
  PoseGraphOptimizerSummary summary;
  summary.initial_cost = Cost(p);
  if (p.num_vars == 0) {
    summary.final_cost = summary.initial_cost;
    summary.converged = true;
    summary.message = "no variables";
  } else if (p.num_vars <= options_.dense_max_nodes) {
    DenseSolver solver(p);
    summary = RunLm(&p, &solver, options_, summary);
  } else {
    SparseSolver solver(p);
    summary = RunLm(&p, &solver, options_, summary);
  }
  summary.seconds = timer.ElapsedSeconds();
  return summary;
}

}  // namespace scal3r
