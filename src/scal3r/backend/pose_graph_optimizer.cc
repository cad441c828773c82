#include "scal3r/backend/pose_graph_optimizer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

#include <omp.h>

#include <Eigen/CholmodSupport>
#include <Eigen/Dense>
#include <Eigen/Sparse>

#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {
namespace {

using SparseMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;

// A factor as the inner loops see it: its node values by pointer and its variable block indices
// (-1: the node is held fixed), resolved once per solve instead of two map lookups per use.
struct ResolvedFactor {
  const PoseGraphFactor* factor;
  Rigid3d* x_a;
  Rigid3d* x_b;
  int a = -1, b = -1;
};

struct Problem {
  std::map<node_t, Rigid3d>* values;
  std::vector<ResolvedFactor> factors;
  std::vector<Rigid3d*> variables;  // block index -> value
  std::unordered_map<node_t, int> index;  // variable node -> block index
  int num_vars = 0;
};

double Cost(const Problem& p) {
  double cost = 0.0;
  for (const ResolvedFactor& f : p.factors) cost += FactorCost(*f.factor, *f.x_a, *f.x_b);
  return cost;
}

// Calls add(k, slot, block) for the lower-triangular blocks of J^T W J of factor k (slot 0: a a,
// 1: b b, 2: the off-diagonal block, lower (max, min); a factor whose two ends are the same node
// adds its cross terms to slot 0) and accumulates the gradient J^T W r into g.
template <typename AddBlock>
void Linearize(const Problem& p, Eigen::VectorXd* g, AddBlock&& add) {
  g->setZero(6 * p.num_vars);
  for (size_t k = 0; k < p.factors.size(); ++k) {
    const ResolvedFactor& rf = p.factors[k];
    const int a = rf.a, b = rf.b;
    if (a < 0 && b < 0) continue;
    const PoseGraphFactor& f = *rf.factor;
    Vector6d e;
    Matrix6d J_a, J_b;
    EvaluateFactorError(f, *rf.x_a, *rf.x_b, &e, &J_a, &J_b);
    const Vector6d r = f.sqrt_information * e;
    const double w = f.robust.Weight(r.norm());
    const Matrix6d A = f.sqrt_information * J_a;
    const Matrix6d B = f.sqrt_information * J_b;
    if (a >= 0) {
      add(k, 0, a, a, Matrix6d(w * A.transpose() * A));
      g->segment<6>(6 * a) += w * A.transpose() * r;
    }
    if (b >= 0) {
      add(k, 1, b, b, Matrix6d(w * B.transpose() * B));
      g->segment<6>(6 * b) += w * B.transpose() * r;
    }
    if (a >= 0 && b >= 0) {
      if (a > b) {
        add(k, 2, a, b, Matrix6d(w * A.transpose() * B));
      } else if (b > a) {
        add(k, 2, b, a, Matrix6d(w * B.transpose() * A));
      } else {
        // Both ends the same node: the cross terms land on the diagonal block.
        add(k, 0, a, a, Matrix6d(w * (A.transpose() * B + B.transpose() * A)));
      }
    }
  }
}

void Retract(Problem* p, const Eigen::VectorXd& delta) {
  for (int i = 0; i < p->num_vars; ++i) {
    Rigid3d& x = *p->variables[static_cast<size_t>(i)];
    x = x.Compose(Rigid3d::Exp(delta.segment<6>(6 * i)));
  }
}

// CHOLMOD's supernodal factorisation opens OpenMP regions with a fixed 4 threads
// (CHOLMOD_OMP_NUM_THREADS in Debian's build) whatever OMP_NUM_THREADS says; on a 2-core machine
// their spin-waiting cost more than the factorisation. With dynamic adjustment on and one thread
// as this thread's limit, libgomp runs those regions on the calling thread alone. Both settings
// are this thread's own (OpenMP data-environment ICVs) and are restored at the end of the scope.
class SingleThreadedOpenMp {
 public:
  SingleThreadedOpenMp() : dynamic_(omp_get_dynamic()), max_threads_(omp_get_max_threads()) {
    omp_set_dynamic(1);
    omp_set_num_threads(1);
  }
  ~SingleThreadedOpenMp() {
    omp_set_num_threads(max_threads_);
    omp_set_dynamic(dynamic_);
  }
  SingleThreadedOpenMp(const SingleThreadedOpenMp&) = delete;
  SingleThreadedOpenMp& operator=(const SingleThreadedOpenMp&) = delete;

 private:
  int dynamic_, max_threads_;
};

// Normal equations in a reusable sparse structure, solved with CHOLMOD's supernodal Cholesky
// (AMD ordering: the least fill of AMD, METIS and nested dissection on the bench pgo stream).
// Where each factor's blocks live in the value array is found once; assembly then writes there
// directly. The numeric factorisation runs under SingleThreadedOpenMp (above).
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
    for (const ResolvedFactor& f : p.factors) {
      if (f.a < 0 || f.b < 0 || f.a == f.b) continue;
      add(std::max(f.a, f.b), std::min(f.a, f.b));
    }
    H_.resize(6 * p.num_vars, 6 * p.num_vars);
    H_.setFromTriplets(triplets.begin(), triplets.end());
    H_.makeCompressed();
    FindDiagonal();
    // Per factor and slot (as Linearize numbers them), the offsets of the block's six columns'
    // first entries.
    offsets_.assign(p.factors.size() * 3 * 6, -1);
    for (size_t k = 0; k < p.factors.size(); ++k) {
      const auto set = [&](int slot, int i, int j) {
        int* out = &offsets_[(k * 3 + static_cast<size_t>(slot)) * 6];
        for (int c = 0; c < 6; ++c) out[c] = Find(i == j ? 6 * i + c : 6 * i, 6 * j + c);
      };
      const int a = p.factors[k].a, b = p.factors[k].b;
      if (a >= 0) set(0, a, a);
      if (b >= 0) set(1, b, b);
      if (a >= 0 && b >= 0 && a != b) set(2, std::max(a, b), std::min(a, b));
    }
    solver_.analyzePattern(H_);
  }

  void Build(const Problem& p, Eigen::VectorXd* g) {
    std::fill(H_.valuePtr(), H_.valuePtr() + H_.nonZeros(), 0.0);
    double* base = H_.valuePtr();
    Linearize(p, g, [&](size_t k, int slot, int i, int j, const Matrix6d& block) {
      const int* offset = &offsets_[(k * 3 + static_cast<size_t>(slot)) * 6];
      if (i == j) {
        for (int c = 0; c < 6; ++c) {
          double* values = base + offset[c];
          for (int r = c; r < 6; ++r) *values++ += block(r, c);
        }
      } else {
        for (int c = 0; c < 6; ++c) {
          double* values = base + offset[c];
          for (int r = 0; r < 6; ++r) values[r] += block(r, c);
        }
      }
    });
    diagonal_ = H_.diagonal();
  }

  // The value index of entry (row, col), which the pattern holds.
  int Find(int row, int col) const {
    const int* rows = H_.innerIndexPtr() + H_.outerIndexPtr()[col];
    const int count = H_.outerIndexPtr()[col + 1] - H_.outerIndexPtr()[col];
    return H_.outerIndexPtr()[col] + static_cast<int>(std::lower_bound(rows, rows + count, row) - rows);
  }

  // Pointers to the diagonal entries of H_ (found once; the pattern never changes).
  void FindDiagonal() {
    diagonal_index_.resize(H_.cols());
    for (int col = 0; col < H_.cols(); ++col) diagonal_index_[col] = Find(col, col);
  }

  // Solves (H + lambda diag(H)) x = -g; false if the factorisation fails.
  bool Solve(double lambda, const Eigen::VectorXd& g, Eigen::VectorXd* x) {
    // Damp in place and restore afterwards (no copy of the matrix).
    double* values = H_.valuePtr();
    for (int k = 0; k < H_.cols(); ++k) {
      values[diagonal_index_[k]] = diagonal_(k) + lambda * std::clamp(diagonal_(k), 1e-6, 1e32);
    }
    {
      const SingleThreadedOpenMp single;
      solver_.factorize(H_);
    }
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
  std::vector<int> offsets_;
  Eigen::CholmodSupernodalLLT<SparseMatrix, Eigen::Lower> solver_;
};

class DenseSolver {
 public:
  explicit DenseSolver(const Problem& p) : H_(6 * p.num_vars, 6 * p.num_vars) {}
  void Build(const Problem& p, Eigen::VectorXd* g) {
    H_.setZero();
    Linearize(p, g, [&](size_t, int, int i, int j, const Matrix6d& block) { H_.block<6, 6>(6 * i, 6 * j) += block; });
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
  summary.cost_history.push_back(cost);
  double lambda = o.initial_lambda;
  double nu = 2.0;
  Eigen::VectorXd g, delta;
  bool rebuild = true;
  std::vector<Rigid3d> backup;
  summary.message = "iteration limit reached";
  for (int iter = 0; iter < o.max_iterations; ++iter) {
    if (rebuild) {
      const Timer build_timer;
      solver->Build(*p, &g);
      summary.linearize_s += build_timer.ElapsedSeconds();
      if (g.size() == 0 || g.cwiseAbs().maxCoeff() <= o.gradient_tolerance) {
        summary.converged = true;
        summary.message = "gradient tolerance reached";
        break;
      }
    }
    ++summary.iterations;
    summary.cost_history.push_back(cost);  // replaced by the new cost if the step is taken
    const Timer solve_timer;
    const bool solved = solver->Solve(lambda, g, &delta);
    summary.factorize_s += solve_timer.ElapsedSeconds();
    if (!solved) {
      lambda *= nu;
      nu *= 2.0;
      rebuild = false;
      continue;
    }
    double x_norm = 0.0;
    for (const Rigid3d* x : p->variables) x_norm += x->translation().squaredNorm();
    x_norm = std::sqrt(x_norm);
    if (delta.norm() <= o.parameter_tolerance * (x_norm + o.parameter_tolerance)) {
      summary.converged = true;
      summary.message = "parameter tolerance reached";
      break;
    }
    // Predicted decrease of the (reweighted) quadratic model.
    const double predicted = -(g.dot(delta) + 0.5 * solver->Quadratic(delta));
    backup.clear();
    for (const Rigid3d* x : p->variables) backup.push_back(*x);
    const Timer evaluate_timer;
    Retract(p, delta);
    const double new_cost = Cost(*p);
    summary.evaluate_s += evaluate_timer.ElapsedSeconds();
    const double actual = cost - new_cost;
    if (std::isfinite(new_cost) && actual > 0.0) {
      ++summary.successful_steps;
      const double rho = predicted > 0.0 ? actual / predicted : 1.0;
      lambda *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3));
      lambda = std::max(lambda, 1e-12);
      nu = 2.0;
      const double relative = actual / std::max(cost, std::numeric_limits<double>::min());
      cost = new_cost;
      summary.cost_history.back() = cost;
      rebuild = true;
      if (relative <= o.function_tolerance) {
        summary.converged = true;
        summary.message = "function tolerance reached";
        break;
      }
    } else {
      for (size_t i = 0; i < backup.size(); ++i) *p->variables[i] = backup[i];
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
  for (const node_t id : variables) {
    const auto it = values->find(id);
    SCAL3R_THROW_CHECK(it != values->end()) << "variable node " << id << " has no value";
    if (p.index.emplace(id, p.num_vars).second) {
      ++p.num_vars;
      p.variables.push_back(&it->second);
    }
  }
  p.factors.reserve(factors.size());
  for (const PoseGraphFactor* f : factors) {
    const auto a = values->find(f->a), b = values->find(f->b);
    SCAL3R_THROW_CHECK(a != values->end() && b != values->end())
        << "factor between " << f->a << " and " << f->b << " refers to a node without a value";
    ResolvedFactor r{f, &a->second, &b->second};
    if (const auto ia = p.index.find(f->a); ia != p.index.end()) r.a = ia->second;
    if (f->kind != PoseGraphFactor::Kind::kPrior) {
      if (const auto ib = p.index.find(f->b); ib != p.index.end()) r.b = ib->second;
    }
    p.factors.push_back(r);
  }
  PoseGraphOptimizerSummary summary;
  summary.initial_cost = Cost(p);
  if (p.num_vars == 0) {
    summary.final_cost = summary.initial_cost;
    summary.converged = true;
    summary.message = "no variables";
  } else if (p.num_vars <= options_.dense_max_nodes) {
    const Timer setup;
    DenseSolver solver(p);
    summary.setup_s = setup.ElapsedSeconds();
    summary = RunLm(&p, &solver, options_, summary);
  } else {
    const Timer setup;
    SparseSolver solver(p);
    summary.setup_s = setup.ElapsedSeconds();
    summary = RunLm(&p, &solver, options_, summary);
  }
  summary.seconds = timer.ElapsedSeconds();
  return summary;
}

}  // namespace scal3r
