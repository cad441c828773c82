#include "scal3r/backend/pose_graph_optimizer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <thread>
#include <unordered_map>

#include <cholmod.h>
#include <Eigen/Dense>

#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {
namespace {


// A factor as the inner loops see it: its node values by pointer and its variable block indices
// (-1: the node is held fixed), resolved once per solve instead of two map lookups per use.
struct ResolvedFactor {
  const PoseGraphFactor* factor;
  Rigid3d* x_a;
  Rigid3d* x_b;
  int a = -1, b = -1;
  bool diagonal_sqrt_information = false;  // W diagonal: W J is a row scaling
  bool rejected = false;                   // left out after an outlier-rejection round
};

// Large problems are linearised and costed in two fixed parts (factors split at the median of
// their lower variable index, so that factors sharing an off-diagonal block share a part), each
// part summing in factor order and the parts added in a fixed order: the result does not depend
// on how many threads run them.
constexpr size_t kMinFactorsForTwoParts = 2048;

struct Problem {
  std::map<node_t, Rigid3d>* values;
  std::vector<ResolvedFactor> factors;
  std::vector<Rigid3d*> variables;  // block index -> value
  std::unordered_map<node_t, int> index;  // variable node -> block index
  int num_vars = 0;
  std::vector<std::vector<int>> parts;  // factor indices per part (one or two parts)
  int num_threads = 1;
};

void SplitIntoParts(Problem* p) {
  p->parts.clear();
  std::vector<int> all(p->factors.size());
  for (size_t k = 0; k < all.size(); ++k) all[k] = static_cast<int>(k);
  if (p->factors.size() < kMinFactorsForTwoParts) {
    p->parts.push_back(std::move(all));
    return;
  }
  const auto key = [&](int k) {
    const ResolvedFactor& f = p->factors[static_cast<size_t>(k)];
    if (f.a < 0) return f.b;
    if (f.b < 0) return f.a;
    return std::min(f.a, f.b);
  };
  std::vector<int> keys(all.size());
  for (size_t k = 0; k < all.size(); ++k) keys[k] = key(static_cast<int>(k));
  std::vector<int> sorted = keys;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
  const int split = sorted[sorted.size() / 2];
  p->parts.resize(2);
  for (size_t k = 0; k < all.size(); ++k) p->parts[keys[k] < split ? 0 : 1].push_back(static_cast<int>(k));
}

// Runs fn(part) for every part, the second on a helper thread when the problem allows two.
template <typename Fn>
void ForEachPart(const Problem& p, Fn&& fn) {
  if (p.parts.size() == 2 && p.num_threads >= 2) {
    std::thread helper([&] { fn(1); });
    fn(0);
    helper.join();
  } else {
    for (size_t t = 0; t < p.parts.size(); ++t) fn(static_cast<int>(t));
  }
}

double Cost(const Problem& p) {
  double part_cost[2] = {0.0, 0.0};
  ForEachPart(p, [&](int t) {
    double cost = 0.0;
    for (const int k : p.parts[static_cast<size_t>(t)]) {
      const ResolvedFactor& f = p.factors[static_cast<size_t>(k)];
      if (!f.rejected) cost += FactorCost(*f.factor, *f.x_a, *f.x_b);
    }
    part_cost[t] = cost;
  });
  return part_cost[0] + part_cost[1];
}

// For the factors of one part: calls add(k, slot, i, j, block) for the lower-triangular blocks of
// J^T W J of factor k (slot 0: a a, 1: b b, 2: the off-diagonal block, lower (max, min); a factor
// whose two ends are the same node adds its cross terms to slot 0) and accumulates the gradient
// J^T W r into g (set to zero first).
template <typename AddBlock>
void Linearize(const Problem& p, const std::vector<int>& part, Eigen::VectorXd* g, AddBlock&& add) {
  g->setZero(6 * p.num_vars);
  for (const int index : part) {
    const size_t k = static_cast<size_t>(index);
    const ResolvedFactor& rf = p.factors[k];
    const int a = rf.a, b = rf.b;
    if ((a < 0 && b < 0) || rf.rejected) continue;
    const PoseGraphFactor& f = *rf.factor;
    Vector6d e;
    Matrix6d J_a, J_b;
    EvaluateFactorError(f, *rf.x_a, *rf.x_b, &e, a >= 0 ? &J_a : nullptr, b >= 0 ? &J_b : nullptr);
    Vector6d r;
    Matrix6d A, B;
    if (rf.diagonal_sqrt_information) {
      const Vector6d d = f.sqrt_information.diagonal();
      r = d.cwiseProduct(e);
      if (a >= 0) A = d.asDiagonal() * J_a;
      if (b >= 0) B = d.asDiagonal() * J_b;
    } else {
      r = f.sqrt_information * e;
      if (a >= 0) A.noalias() = f.sqrt_information * J_a;
      if (b >= 0) B.noalias() = f.sqrt_information * J_b;
    }
    const double w = f.robust.Weight(r.norm());
    if (w != 1.0) {
      // Scale once: (sqrt(w) A)^T (sqrt(w) B) = w A^T B; the gradient w A^T r.
      const double sw = std::sqrt(w);
      if (a >= 0) A *= sw;
      if (b >= 0) B *= sw;
      r *= sw;
    }
    if (a >= 0) {
      Matrix6d block;
      block.noalias() = A.transpose() * A;
      add(k, 0, a, a, block);
      g->segment<6>(6 * a).noalias() += A.transpose() * r;
    }
    if (b >= 0) {
      Matrix6d block;
      block.noalias() = B.transpose() * B;
      add(k, 1, b, b, block);
      g->segment<6>(6 * b).noalias() += B.transpose() * r;
    }
    if (a >= 0 && b >= 0) {
      Matrix6d block;
      if (a > b) {
        block.noalias() = A.transpose() * B;
        add(k, 2, a, b, block);
      } else if (b > a) {
        block.noalias() = B.transpose() * A;
        add(k, 2, b, a, block);
      } else {
        // Both ends the same node: the cross terms land on the diagonal block.
        block.noalias() = A.transpose() * B;
        add(k, 0, a, a, Matrix6d(block + block.transpose()));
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

// The block pattern of the normal equations' lower triangle: per block column, its sorted block
// rows (the diagonal block first), blocks numbered by place[block].
std::vector<std::vector<int>> LowerBlockPattern(const Problem& p, const std::vector<int>& place) {
  std::vector<std::vector<int>> rows_of_column(static_cast<size_t>(p.num_vars));
  for (int i = 0; i < p.num_vars; ++i) {
    const int pi = place[static_cast<size_t>(i)];
    rows_of_column[static_cast<size_t>(pi)].push_back(pi);
  }
  for (const ResolvedFactor& f : p.factors) {
    if (f.a < 0 || f.b < 0 || f.a == f.b) continue;
    const int pa = place[static_cast<size_t>(f.a)], pb = place[static_cast<size_t>(f.b)];
    rows_of_column[static_cast<size_t>(std::min(pa, pb))].push_back(std::max(pa, pb));
  }
  for (auto& rows : rows_of_column) {
    std::sort(rows.begin(), rows.end());
    rows.erase(std::unique(rows.begin(), rows.end()), rows.end());
  }
  return rows_of_column;
}

// CHOLMOD's supernodal factorisation opens OpenMP regions with a fixed 4 threads
// (CHOLMOD_OMP_NUM_THREADS in Debian's build) whatever OMP_NUM_THREADS says; on a 2-core machine
// their spin-waiting cost more than the factorisation. Run inside a host `teams` region with a
// thread limit of 1 (OpenMP 5.0: the limit is this region's own data-environment ICV), libgomp
// gives every nested region one thread without asking the system (dynamic adjustment, tried first,
// made two system calls per region: ~10 % of a factorisation).
template <typename F>
void WithOneOpenMpThread(F&& f) {
#pragma omp teams num_teams(1) thread_limit(1)
  f();
}

// Normal equations in a reusable sparse structure, solved with CHOLMOD's supernodal Cholesky.
// The fill-reducing ordering is computed once per solve on the graph of 6x6 blocks (AMD and a
// postorder, by CHOLMOD on the block pattern; on the bench pgo stream AMD gave less fill than
// METIS or nested dissection) and applied while the matrix is assembled, so that CHOLMOD factors
// it in its natural order: no permuted transposes per factorisation (two per call with a
// permutation and a lower triangle: ~20 % of its time). Where each factor's blocks live in the
// value array is found once; assembly then writes there directly.
class SparseSolver {
 public:
  explicit SparseSolver(const Problem& p) : n_(6 * p.num_vars) {
    common_.print = 0;
    common_.error_handler = nullptr;
    OrderBlocks(p);
    // Pattern (permuted, lower triangle): diagonal blocks and the blocks of every factor.
    const std::vector<std::vector<int>> rows_of_block_col = LowerBlockPattern(p, position_);
    col_ptr_.assign(static_cast<size_t>(n_) + 1, 0);
    for (int bj = 0; bj < p.num_vars; ++bj) {
      const auto& rows = rows_of_block_col[static_cast<size_t>(bj)];
      for (int c = 0; c < 6; ++c) {
        const int col = 6 * bj + c;
        // The diagonal block holds rows c..5 of this column; every other block six rows.
        const int count = (6 - c) + 6 * static_cast<int>(rows.size() - 1);
        col_ptr_[static_cast<size_t>(col) + 1] = col_ptr_[static_cast<size_t>(col)] + count;
      }
    }
    row_index_.resize(static_cast<size_t>(col_ptr_.back()));
    for (int bj = 0; bj < p.num_vars; ++bj) {
      const auto& rows = rows_of_block_col[static_cast<size_t>(bj)];
      for (int c = 0; c < 6; ++c) {
        int* out = row_index_.data() + col_ptr_[static_cast<size_t>(6 * bj + c)];
        for (const int bi : rows) {
          for (int r = bi == bj ? c : 0; r < 6; ++r) *out++ = 6 * bi + r;
        }
      }
    }
    values_.assign(row_index_.size(), 0.0);
    // Per factor, the offsets of its stored off-diagonal block's six columns' first entries, and
    // whether the block is stored transposed (its permuted row block comes before its column
    // block). Diagonal blocks are summed per part and written at the end.
    offsets_.assign(p.factors.size() * 6, -1);
    transposed_.assign(p.factors.size(), 0);
    for (size_t k = 0; k < p.factors.size(); ++k) {
      const int a = p.factors[k].a, b = p.factors[k].b;
      if (a < 0 || b < 0 || a == b) continue;
      int pi = position_[static_cast<size_t>(std::max(a, b))], pj = position_[static_cast<size_t>(std::min(a, b))];
      if (pi < pj) {
        std::swap(pi, pj);
        transposed_[k] = 1;
      }
      for (int c = 0; c < 6; ++c) offsets_[k * 6 + static_cast<size_t>(c)] = Find(6 * pi, 6 * pj + c);
    }
    // Symbolic analysis in the natural order of the permuted matrix (no postorder: the block
    // order is already postordered).
    common_.nmethods = 1;
    common_.method[0].ordering = CHOLMOD_NATURAL;
    common_.postorder = 0;
    common_.supernodal = CHOLMOD_SUPERNODAL;
    cholmod_sparse A = View();
    factor_ = cholmod_analyze(&A, &common_);
    SCAL3R_THROW_CHECK(factor_ != nullptr) << "CHOLMOD's symbolic analysis failed (status " << common_.status << ")";
  }
  ~SparseSolver() { cholmod_free_factor(&factor_, &common_); }
  SparseSolver(const SparseSolver&) = delete;
  SparseSolver& operator=(const SparseSolver&) = delete;

  void Build(const Problem& p, Eigen::VectorXd* g) {
    std::fill(values_.begin(), values_.end(), 0.0);
    double* base = values_.data();
    const size_t parts = p.parts.size();
    part_gradient_.resize(parts);
    part_diagonal_.resize(parts);
    ForEachPart(p, [&](int t) {
      std::vector<Matrix6d>& diagonal = part_diagonal_[static_cast<size_t>(t)];
      diagonal.assign(static_cast<size_t>(p.num_vars), Matrix6d::Zero());
      Linearize(p, p.parts[static_cast<size_t>(t)], &part_gradient_[static_cast<size_t>(t)],
                [&](size_t k, int, int i, int j, const Matrix6d& block) {
                  if (i == j) {
                    diagonal[static_cast<size_t>(i)] += block;
                    return;
                  }
                  const int* offset = &offsets_[k * 6];
                  const Matrix6d stored = transposed_[k] != 0 ? Matrix6d(block.transpose()) : block;
                  for (int c = 0; c < 6; ++c) {
                    double* values = base + offset[c];
                    for (int r = 0; r < 6; ++r) values[r] += stored(r, c);
                  }
                });
    });
    *g = part_gradient_[0];
    for (size_t t = 1; t < parts; ++t) *g += part_gradient_[t];
    diagonal_.resize(n_);
    for (int i = 0; i < p.num_vars; ++i) {
      Matrix6d block = part_diagonal_[0][static_cast<size_t>(i)];
      for (size_t t = 1; t < parts; ++t) block += part_diagonal_[t][static_cast<size_t>(i)];
      const int first = 6 * position_[static_cast<size_t>(i)];
      for (int c = 0; c < 6; ++c) {
        double* values = base + col_ptr_[static_cast<size_t>(first + c)];  // the diagonal entry first
        for (int r = c; r < 6; ++r) *values++ = block(r, c);
        diagonal_(first + c) = block(c, c);
      }
    }
  }

  // The value index of entry (row, col) of the permuted lower triangle, which the pattern holds.
  int Find(int row, int col) const {
    const int* begin = row_index_.data() + col_ptr_[static_cast<size_t>(col)];
    const int* end = row_index_.data() + col_ptr_[static_cast<size_t>(col) + 1];
    const int* it = std::lower_bound(begin, end, row);
    SCAL3R_CHECK(it != end && *it == row);
    return static_cast<int>(it - row_index_.data());
  }

  // Solves (H + lambda diag(H)) x = -g; false if the factorisation fails.
  bool Solve(double lambda, const Eigen::VectorXd& g, Eigen::VectorXd* x) {
    // Damp in place, factorise, restore (no copy of the matrix; each column's first entry is its
    // diagonal).
    for (int k = 0; k < n_; ++k) {
      values_[static_cast<size_t>(col_ptr_[static_cast<size_t>(k)])] = diagonal_(k) + lambda * std::clamp(diagonal_(k), 1e-6, 1e32);
    }
    cholmod_sparse A = View();
    bool ok = false;
    WithOneOpenMpThread([&] { ok = cholmod_factorize(&A, factor_, &common_) != 0; });
    ok = ok && common_.status == CHOLMOD_OK && factor_->minor == factor_->n;
    for (int k = 0; k < n_; ++k) values_[static_cast<size_t>(col_ptr_[static_cast<size_t>(k)])] = diagonal_(k);
    if (ok) {
      // Right-hand side in the permuted order.
      rhs_.resize(n_);
      for (size_t i = 0; i < position_.size(); ++i) {
        rhs_.segment<6>(6 * position_[i]) = -g.segment<6>(6 * static_cast<Eigen::Index>(i));
      }
      cholmod_dense b{};
      b.nrow = static_cast<size_t>(n_);
      b.ncol = 1;
      b.nzmax = b.d = static_cast<size_t>(n_);
      b.x = rhs_.data();
      b.xtype = CHOLMOD_REAL;
      b.dtype = CHOLMOD_DOUBLE;
      cholmod_dense* solution = nullptr;
      WithOneOpenMpThread([&] { solution = cholmod_solve(CHOLMOD_A, factor_, &b, &common_); });
      ok = solution != nullptr;
      if (ok) {
        const double* xs = static_cast<const double*>(solution->x);
        x->resize(n_);
        for (size_t i = 0; i < position_.size(); ++i) {
          x->segment<6>(6 * static_cast<Eigen::Index>(i)) = Eigen::Map<const Vector6d>(xs + 6 * position_[i]);
        }
        cholmod_free_dense(&solution, &common_);
      }
    }
    return ok && x->allFinite();
  }

  // delta^T H delta with H symmetric (stored lower, permuted).
  double Quadratic(const Eigen::VectorXd& d) const {
    Eigen::VectorXd permuted(n_);
    for (size_t i = 0; i < position_.size(); ++i) {
      permuted.segment<6>(6 * position_[i]) = d.segment<6>(6 * static_cast<Eigen::Index>(i));
    }
    double sum = 0.0;
    for (int col = 0; col < n_; ++col) {
      for (int k = col_ptr_[static_cast<size_t>(col)]; k < col_ptr_[static_cast<size_t>(col) + 1]; ++k) {
        const int row = row_index_[static_cast<size_t>(k)];
        const double v = values_[static_cast<size_t>(k)] * permuted(col) * permuted(row);
        sum += row == col ? v : 2.0 * v;
      }
    }
    return sum;
  }

 private:
  // position_[block] = its place in the fill-reducing order: AMD on the block graph, postordered
  // (CHOLMOD's analysis of the block pattern).
  void OrderBlocks(const Problem& p) {
    const int nb = p.num_vars;
    std::vector<int> identity(static_cast<size_t>(nb));
    for (int i = 0; i < nb; ++i) identity[static_cast<size_t>(i)] = i;
    std::vector<int> ptr(static_cast<size_t>(nb) + 1, 0), index;
    const std::vector<std::vector<int>> adjacent = LowerBlockPattern(p, identity);
    for (int i = 0; i < nb; ++i) {
      index.insert(index.end(), adjacent[static_cast<size_t>(i)].begin(), adjacent[static_cast<size_t>(i)].end());
      ptr[static_cast<size_t>(i) + 1] = static_cast<int>(index.size());
    }
    cholmod_sparse B{};
    B.nrow = B.ncol = static_cast<size_t>(nb);
    B.nzmax = index.size();
    B.p = ptr.data();
    B.i = index.data();
    B.stype = -1;  // lower triangle
    B.itype = CHOLMOD_INT;
    B.xtype = CHOLMOD_PATTERN;
    B.dtype = CHOLMOD_DOUBLE;
    B.sorted = 1;
    B.packed = 1;
    common_.nmethods = 1;
    common_.method[0].ordering = CHOLMOD_AMD;
    common_.postorder = 1;
    common_.supernodal = CHOLMOD_SIMPLICIAL;
    cholmod_factor* symbolic = cholmod_analyze(&B, &common_);
    SCAL3R_THROW_CHECK(symbolic != nullptr) << "CHOLMOD's ordering of the block graph failed (status "
                                            << common_.status << ")";
    const int* perm = static_cast<const int*>(symbolic->Perm);
    position_.resize(static_cast<size_t>(nb));
    for (int k = 0; k < nb; ++k) position_[static_cast<size_t>(perm[k])] = k;
    cholmod_free_factor(&symbolic, &common_);
  }

  cholmod_sparse View() {
    cholmod_sparse A{};
    A.nrow = A.ncol = static_cast<size_t>(n_);
    A.nzmax = values_.size();
    A.p = col_ptr_.data();
    A.i = row_index_.data();
    A.x = values_.data();
    A.stype = -1;
    A.itype = CHOLMOD_INT;
    A.xtype = CHOLMOD_REAL;
    A.dtype = CHOLMOD_DOUBLE;
    A.sorted = 1;
    A.packed = 1;
    return A;
  }

  // CHOLMOD's workspace, started first and finished last (also when the constructor throws).
  struct Common : cholmod_common {
    Common() { cholmod_start(this); }
    ~Common() { cholmod_finish(this); }
    Common(const Common&) = delete;
    Common& operator=(const Common&) = delete;
  };

  int n_;
  Common common_;
  cholmod_factor* factor_ = nullptr;
  std::vector<int> position_;  // block -> its place in the order
  std::vector<int> col_ptr_, row_index_;
  std::vector<double> values_;
  Eigen::VectorXd diagonal_, rhs_;
  std::vector<int> offsets_;
  std::vector<char> transposed_;
  std::vector<Eigen::VectorXd> part_gradient_;
  std::vector<std::vector<Matrix6d>> part_diagonal_;
};

class DenseSolver {
 public:
  explicit DenseSolver(const Problem& p) : H_(6 * p.num_vars, 6 * p.num_vars) {}
  void Build(const Problem& p, Eigen::VectorXd* g) {
    H_.setZero();
    g->setZero(6 * p.num_vars);
    Eigen::VectorXd part_g;
    for (const std::vector<int>& part : p.parts) {
      Linearize(p, part, &part_g, [&](size_t, int, int i, int j, const Matrix6d& block) {
        H_.block<6, 6>(6 * i, 6 * j) += block;
      });
      *g += part_g;
    }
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

// Marks the factors whose whitened residual norm exceeds `threshold` at the current values as
// rejected; returns how many.
int RejectOutliers(Problem* p, double threshold) {
  int rejected = 0;
  for (ResolvedFactor& f : p->factors) {
    if (f.rejected || f.factor->kind == PoseGraphFactor::Kind::kPrior) continue;
    Vector6d e;
    EvaluateFactorError(*f.factor, *f.x_a, *f.x_b, &e, nullptr, nullptr);
    if ((f.factor->sqrt_information * e).norm() > threshold) {
      f.rejected = true;
      ++rejected;
    }
  }
  return rejected;
}

// LM to convergence, then (reject_above > 0) up to rejection_rounds rounds of: leave out the
// factors above the threshold, solve again from there.
template <typename Solver>
PoseGraphOptimizerSummary SolveWithRejection(Problem* p, Solver* solver, const PoseGraphOptimizerOptions& o,
                                             PoseGraphOptimizerSummary summary) {
  summary = RunLm(p, solver, o, summary);
  for (int round = 0; o.reject_above > 0.0 && round < o.rejection_rounds; ++round) {
    const int rejected = RejectOutliers(p, o.reject_above);
    if (rejected == 0) break;
    summary.rejected_factors += rejected;
    PoseGraphOptimizerSummary next;
    next.initial_cost = Cost(*p);
    next = RunLm(p, solver, o, next);
    summary.iterations += next.iterations;
    summary.successful_steps += next.successful_steps;
    summary.linearize_s += next.linearize_s;
    summary.factorize_s += next.factorize_s;
    summary.evaluate_s += next.evaluate_s;
    summary.cost_history.insert(summary.cost_history.end(), next.cost_history.begin(), next.cost_history.end());
    summary.final_cost = next.final_cost;
    summary.converged = next.converged;
    summary.message = next.message;
  }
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
  SCAL3R_CHECK_OPTION_GE(num_threads, 1);
  SCAL3R_CHECK_OPTION_GE(reject_above, 0.0);
  SCAL3R_CHECK_OPTION_GE(rejection_rounds, 0);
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
    r.diagonal_sqrt_information = f->sqrt_information.isDiagonal(0.0);
    if (const auto ia = p.index.find(f->a); ia != p.index.end()) r.a = ia->second;
    if (f->kind != PoseGraphFactor::Kind::kPrior) {
      if (const auto ib = p.index.find(f->b); ib != p.index.end()) r.b = ib->second;
    }
    p.factors.push_back(r);
  }
  p.num_threads = options_.num_threads;
  SplitIntoParts(&p);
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
    summary = SolveWithRejection(&p, &solver, options_, summary);
  } else {
    const Timer setup;
    SparseSolver solver(p);
    summary.setup_s = setup.ElapsedSeconds();
    summary = SolveWithRejection(&p, &solver, options_, summary);
  }
  summary.seconds = timer.ElapsedSeconds();
  return summary;
}

}  // namespace scal3r
