// scal3r bench pgo: the online pose-graph backend on a Scal3R-like stream built from a KITTI
// trajectory (K relative-pose edges per frame with noise growing with the gap, gross outliers,
// identity edges at resets, loop edges where the path revisits itself), and our batch solver
// against plain Ceres on the shipped g2o graphs, all in one process.
#include "scal3r/exe/bench_pgo.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <optional>
#include <random>
#include <set>
#include <thread>

#include <ceres/ceres.h>
#include <Eigen/Cholesky>
#include <nlohmann/json.hpp>

#include "scal3r/backend/g2o_graph.h"
#include "scal3r/backend/online_pose_graph.h"
#include "scal3r/backend/scal3r_factors.h"
#include "scal3r/eval/trajectory_metrics.h"
#include "scal3r/geometry/rotation.h"
#include "scal3r/io/g2o_io.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {
namespace {

// One arriving node with its factors (ids as in the g2o file: frames 0..N-1, duplicates 1e6 + k).
struct Arrival {
  node_t id = 0;
  int gt_index = -1;    // pose index in the ground truth, -1 if unknown
  bool duplicate = false;
  Rigid3d step;         // chaining: this node from the previous one (prev_from_this)
  std::vector<PoseGraphFactor> factors;
};


std::vector<Arrival> GenerateStream(const std::vector<Rigid3d>& gt, const BenchPgoOptions& o,
                                    int* num_loops, int* num_outliers) {
  std::mt19937 rng(o.seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double sigma_rot = 0.002, sigma_trans = 0.02;  // true noise at gap 1
  std::vector<Arrival> arrivals;
  std::vector<int> view_gt;  // gt index per view (arrival position)
  std::vector<node_t> view_id;
  const auto true_cur_from_ref = [&](int r_gt, int t_gt) { return gt[t_gt].Inverse() * gt[r_gt]; };
  const auto noisy = [&](const Rigid3d& T, double gap) {
    Vector6d xi;
    const double s = std::sqrt(gap);
    for (int k = 0; k < 6; ++k) xi(k) = normal(rng) * s * (k < 3 ? sigma_rot : sigma_trans);
    return T * Rigid3d::Exp(xi);
  };
  int last_loop = -1000000;
  int duplicates = 0;
  for (int i = 0; i < static_cast<int>(gt.size()); ++i) {
    Arrival a;
    a.id = i;
    a.gt_index = i;
    const int v = static_cast<int>(arrivals.size());
    if (v == 0) {
      a.factors.push_back(AnchorPrior(a.id, gt[0]));
    } else {
      for (int k = 0; k < o.k && v - 1 - k >= 0; ++k) {
        const int rv = v - 1 - k;
        const double gap = static_cast<double>(v - rv);
        Rigid3d measured = noisy(true_cur_from_ref(view_gt[static_cast<size_t>(rv)], i), gap);
        if (uniform(rng) < o.outlier_rate) {
          // A gross failure: the translation replaced by a random 2-10 m vector, the rotation
          // off by up to 20 degrees.
          const Eigen::Vector3d dir = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
          const Eigen::Vector3d axis = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
          measured = Rigid3d(measured.rotation() * SO3d::Exp(axis * DegToRad(20.0) * uniform(rng)),
                             dir * (2.0 + 8.0 * uniform(rng)));
          ++*num_outliers;
        }
        PoseGraphFactor f = RelativePoseFactor(rv, v, measured);
        f.a = view_id[static_cast<size_t>(rv)];
        f.b = a.id;
        a.factors.push_back(f);
        if (k == 0) a.step = measured.Inverse();
      }
      if (i - last_loop >= o.loop_every) {
        int best = -1;
        double best_d = o.loop_distance;
        for (int j = 0; j + o.loop_min_gap <= i; ++j) {
          const double d = (gt[j].translation() - gt[i].translation()).norm();
          if (d < best_d) {
            best_d = d;
            best = j;
          }
        }
        if (best >= 0) {
          if (auto loop = LoopFactor(best, i, noisy(true_cur_from_ref(best, i), 1.0))) {
            loop->a = best;
            loop->b = a.id;
            a.factors.push_back(*loop);
            last_loop = i;
            ++*num_loops;
          }
        }
      }
    }
    arrivals.push_back(a);
    view_gt.push_back(i);
    view_id.push_back(a.id);
    if (o.reset_every > 0 && (i + 1) % o.reset_every == 0) {
      // The overlap view after a reset: the same frame again, joined by an identity edge.
      Arrival d;
      d.id = 1000000 + duplicates++;
      d.gt_index = i;
      d.duplicate = true;
      PoseGraphFactor f = IdentityFactor(0, 1);
      f.a = a.id;
      f.b = d.id;
      d.factors.push_back(f);
      arrivals.push_back(d);
      view_gt.push_back(i);
      view_id.push_back(d.id);
    }
  }
  return arrivals;
}

// Adds `count` wrong loop closures: at random frames (after the first loop_min_gap), a loop edge
// to a random earlier frame at least 50 m away in the ground truth, with a measurement that the
// loop check accepts (up to 30 degrees, up to 10 m) but that has nothing to do with the truth.
// Its own random stream, so the rest of the stream is unchanged.
int InjectFalseLoops(const std::vector<Rigid3d>& gt, const BenchPgoOptions& o, int count,
                     std::vector<Arrival>* arrivals) {
  std::mt19937 rng(o.seed ^ 0x5bd1e995u);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  int injected = 0;
  for (int attempt = 0; injected < count && attempt < 1000 * count; ++attempt) {
    const size_t v = static_cast<size_t>(uniform(rng) * static_cast<double>(arrivals->size()));
    Arrival& a = (*arrivals)[std::min(v, arrivals->size() - 1)];
    if (a.duplicate || a.gt_index < o.loop_min_gap) continue;
    const int j = static_cast<int>(uniform(rng) * (a.gt_index - o.loop_min_gap));
    if ((gt[static_cast<size_t>(j)].translation() - gt[static_cast<size_t>(a.gt_index)].translation()).norm() < 50.0) {
      continue;
    }
    const Eigen::Vector3d axis = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
    const Eigen::Vector3d dir = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
    const Rigid3d wrong(SO3d::Exp(axis * DegToRad(30.0) * uniform(rng)), dir * (10.0 * uniform(rng)));
    if (auto loop = LoopFactor(j, a.gt_index, wrong)) {
      loop->a = j;
      loop->b = a.id;
      a.factors.push_back(*loop);
      ++injected;
    }
  }
  return injected;
}

G2oGraph ToG2o(const std::vector<Arrival>& arrivals, const std::map<node_t, Rigid3d>& initial) {
  G2oGraph g2o;
  for (const Arrival& a : arrivals) {
    g2o.vertices.push_back({a.id, initial.at(a.id)});
    for (const PoseGraphFactor& f : a.factors) {
      if (f.kind != PoseGraphFactor::Kind::kBetween) continue;
      G2oEdge e;
      e.a = f.a;
      e.b = f.b;
      e.a_from_b = f.measured;
      e.information =
          SwapTranslationRotationBlocks(f.sqrt_information.transpose() * f.sqrt_information);
      g2o.edges.push_back(e);
    }
  }
  return g2o;
}

std::vector<Arrival> ArrivalsFromG2o(const G2oGraph& g2o, size_t num_gt) {
  std::map<node_t, size_t> position;
  std::vector<Arrival> arrivals;
  for (const G2oVertex& v : g2o.vertices) {
    position[v.id] = arrivals.size();
    Arrival a;
    a.id = v.id;
    a.gt_index = v.id >= 0 && static_cast<size_t>(v.id) < num_gt ? static_cast<int>(v.id) : -1;
    if (!arrivals.empty()) {
      const Rigid3d& prev = g2o.vertices[arrivals.size() - 1].world_from_node;
      a.step = prev.Inverse() * v.world_from_node;
    } else {
      a.factors.push_back(AnchorPrior(v.id, v.world_from_node));
    }
    arrivals.push_back(a);
  }
  G2oPoseGraphOptions options;
  options.residual = ResidualType::kLog;
  options.robust = RobustKernel::Huber();
  const PoseGraph graph = PoseGraphFromG2o(g2o, options);
  for (const PoseGraphFactor& f : graph.factors()) {
    arrivals[std::max(position.at(f.a), position.at(f.b))].factors.push_back(f);
  }
  return arrivals;
}

double Percentile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5));
  return v[k];
}

// ATE (SE(3)-aligned, evo's definition) of `estimates` against the ground truth, over the
// arrivals with a ground-truth pose and no duplicate.
double Ate(const std::vector<Arrival>& arrivals, const std::map<node_t, Rigid3d>& estimates,
           const std::vector<Rigid3d>& gt) {
  Trajectory ref, est;
  for (const Arrival& a : arrivals) {
    if (a.duplicate || a.gt_index < 0 || estimates.count(a.id) == 0) continue;
    ref.world_from_cam.push_back(gt[static_cast<size_t>(a.gt_index)].ToMatrix());
    est.world_from_cam.push_back(estimates.at(a.id).ToMatrix());
  }
  if (ref.size() < 3) return -1.0;
  ApeOptions options;
  options.alignment = AlignmentMode::kSE3;
  return ComputeApe(ref, est, options).stats.rmse;
}

// The first iteration after which `history` is within `relative` of `best` (-1: never).
int IterationsToWithin(const std::vector<double>& history, double best, double relative) {
  for (size_t k = 0; k < history.size(); ++k) {
    if (history[k] - best <= relative * std::abs(best)) return static_cast<int>(k);
  }
  return -1;
}

// The exact-incremental yardstick (what iSAM2 approximates): at every `every`-th frame, the whole
// graph received so far solved to convergence, warm-started from the previous solve (new nodes
// chained from it). Computed offline, after and apart from the timed streams.
struct SmootherSamples {
  std::vector<Arrival> sampled;           // the sampled arrivals (for Ate)
  std::map<node_t, Rigid3d> estimate;     // each sampled node's estimate when it arrived
  double seconds = 0.0;
  int solves = 0;
};

SmootherSamples ExactIncrementalSmoother(const std::vector<Arrival>& arrivals, const std::vector<Rigid3d>& gt,
                                         int every) {
  SmootherSamples out;
  const Timer timer;
  PoseGraph graph;
  std::vector<PoseGraphFactor> pending;  // factors whose other node has not arrived
  PoseGraphOptimizerOptions so;
  so.function_tolerance = 1e-8;
  so.max_iterations = 30;
  for (size_t v = 0; v < arrivals.size(); ++v) {
    const Arrival& a = arrivals[v];
    graph.SetNode(a.id, v == 0 ? (gt.empty() ? Rigid3d() : gt[0]) : graph.node(arrivals[v - 1].id) * a.step);
    pending.insert(pending.end(), a.factors.begin(), a.factors.end());
    for (auto it = pending.begin(); it != pending.end();) {
      if (graph.HasNode(it->a) && (it->kind == PoseGraphFactor::Kind::kPrior || graph.HasNode(it->b))) {
        graph.AddFactor(*it);
        it = pending.erase(it);
      } else {
        ++it;
      }
    }
    if (v > 0 && !a.duplicate && a.gt_index >= 0 && a.gt_index % every == 0) {
      PoseGraphOptimizer(so).Optimize(&graph, {arrivals.front().id});
      out.sampled.push_back(a);
      out.estimate[a.id] = graph.node(a.id);
      ++out.solves;
    }
  }
  out.seconds = timer.ElapsedSeconds();
  return out;
}

// One pass of the stream through the online optimizer. fps > 0: updates are fed at that rate by
// the wall clock (as the pipeline feeds them between forward passes), so background solves land
// as they would; 0: as fast as it goes (no solve has time to land).
nlohmann::ordered_json RunStream(const std::vector<Arrival>& arrivals, const std::vector<Rigid3d>& gt,
                                 const BenchPgoOptions& o, double fps, const SmootherSamples* smoother,
                                 int num_loops, int num_outliers, bool batch_reference = true) {
  OnlinePoseGraph online{OnlinePoseGraphOptions()};
  std::map<node_t, Rigid3d> initial, online_at_time, chain;
  std::vector<double> update_ms;
  size_t edges = 0;
  const Timer total;
  const auto clock_start = std::chrono::steady_clock::now();
  node_t previous = 0;
  for (size_t v = 0; v < arrivals.size(); ++v) {
    const Arrival& a = arrivals[v];
    if (fps > 0.0) {
      std::this_thread::sleep_until(clock_start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                                      std::chrono::duration<double>(static_cast<double>(v) / fps)));
    }
    const Rigid3d start = v == 0 ? (gt.empty() ? Rigid3d() : gt[0]) : online.Estimate(previous) * a.step;
    chain[a.id] = v == 0 ? start : chain.at(previous) * a.step;
    initial[a.id] = start;
    const Timer timer;
    online.Update(a.id, start, a.factors);
    update_ms.push_back(1e3 * timer.ElapsedSeconds());
    online_at_time[a.id] = online.Estimate(a.id);
    edges += a.factors.size();
    previous = a.id;
  }
  const double stream_s = total.ElapsedSeconds();
  const int solves_during_stream = online.num_global_solves_applied();
  std::optional<PoseGraph> before_finalize;
  if (o.reject_above > 0.0) before_finalize = online.ToPoseGraph();
  const Timer finalize_timer;
  const PoseGraphOptimizerSummary final_summary = online.Finalize();
  const double finalize_s = finalize_timer.ElapsedSeconds();

  nlohmann::ordered_json j;
  if (before_finalize) {
    // The same Finalize with outlier rejection, on a copy of the graph as Finalize found it.
    PoseGraphOptimizerOptions ro = OnlinePoseGraphOptions::FinalizeDefaults();
    ro.reject_above = o.reject_above;
    const Timer rejection_timer;
    const PoseGraphOptimizerSummary rs = PoseGraphOptimizer(ro).Optimize(&*before_finalize, {arrivals.front().id});
    j["rejection_finalize_s"] = rejection_timer.ElapsedSeconds();
    j["rejected_factors"] = rs.rejected_factors;
    if (!gt.empty()) j["ate_final_rejection_m"] = Ate(arrivals, before_finalize->nodes(), gt);
  }
  j["fps"] = fps;
  j["frames"] = arrivals.size();
  j["edges"] = edges;
  j["update_ms_median"] = Percentile(update_ms, 0.5);
  j["update_ms_p99"] = Percentile(update_ms, 0.99);
  j["update_ms_max"] = *std::max_element(update_ms.begin(), update_ms.end());
  j["total_s"] = stream_s + finalize_s;
  j["stream_s"] = stream_s;
  j["finalize_s"] = finalize_s;
  j["final_cost"] = final_summary.final_cost;
  j["finalize_iterations"] = final_summary.iterations;
  j["finalize_successful_steps"] = final_summary.successful_steps;
  j["finalize_converged"] = final_summary.converged;
  j["global_solves_applied"] = solves_during_stream;
  j["loop_edges"] = num_loops;
  j["outlier_edges"] = num_outliers;
  if (fps == 0.0 && batch_reference) {
    // Batch solves of the same graph (once, with the unpaced pass): from the values the nodes
    // were inserted with, and (with a ground truth) from the true poses, which finds the optimum
    // nearest the truth.
    PoseGraph batch = online.ToPoseGraph();
    for (const auto& [id, x] : initial) batch.SetNode(id, x);
    const PoseGraphOptimizerSummary batch_chain_summary =
        PoseGraphOptimizer(PoseGraphOptimizerOptions()).Optimize(&batch, {arrivals.front().id});
    PoseGraphOptimizerSummary batch_summary = batch_chain_summary;
    if (!gt.empty()) {
      PoseGraph from_gt = online.ToPoseGraph();
      for (const Arrival& a : arrivals) {
        if (a.gt_index >= 0) from_gt.SetNode(a.id, gt[static_cast<size_t>(a.gt_index)]);
      }
      batch_summary = PoseGraphOptimizer(PoseGraphOptimizerOptions()).Optimize(&from_gt, {arrivals.front().id});
    }
    j["batch_iterations"] = batch_summary.iterations;
    j["batch_breakdown_s"] = {{"setup", batch_summary.setup_s}, {"linearize", batch_summary.linearize_s},
                              {"factorize", batch_summary.factorize_s}, {"evaluate", batch_summary.evaluate_s}};
    j["batch_ms_per_iteration"] = 1e3 * batch_summary.seconds / std::max(1, batch_summary.iterations);
    // How fast Finalize gets there: iterations until its cost is within 1e-6 / 1e-8 of the best
    // cost known (the batch optimum from the ground truth, or Finalize's own end).
    const double best = std::min(batch_summary.final_cost, final_summary.final_cost);
    j["finalize_iterations_to_1e-6"] = IterationsToWithin(final_summary.cost_history, best, 1e-6);
    j["finalize_iterations_to_1e-8"] = IterationsToWithin(final_summary.cost_history, best, 1e-8);
    j["batch_cost"] = batch_summary.final_cost;
    j["batch_s"] = batch_summary.seconds;
    j["batch_converged"] = batch_summary.converged;
    j["batch_from_insertion_values_cost"] = batch_chain_summary.final_cost;
    j["batch_cost_is_from"] = gt.empty() ? "insertion values" : "ground-truth poses";
    if (!gt.empty()) j["ate_batch_from_insertion_values_m"] = Ate(arrivals, batch.nodes(), gt);
  }
  if (!gt.empty()) {
    j["ate_online_m"] = Ate(arrivals, online_at_time, gt);
    j["ate_final_m"] = Ate(arrivals, online.estimates(), gt);
    j["ate_chain_m"] = Ate(arrivals, chain, gt);
    if (smoother != nullptr && smoother->sampled.size() >= 3) {
      std::map<node_t, Rigid3d> ours;
      for (const Arrival& a : smoother->sampled) ours[a.id] = online_at_time.at(a.id);
      j["smoother_samples"] = smoother->sampled.size();
      j["ate_online_at_samples_m"] = Ate(smoother->sampled, ours, gt);
      j["ate_smoother_at_samples_m"] = Ate(smoother->sampled, smoother->estimate, gt);
      j["online_over_smoother"] = j["ate_online_at_samples_m"].get<double>() / j["ate_smoother_at_samples_m"].get<double>();
    }
  }
  return j;
}

// Each node's value chained from the first ground-truth pose (identity without one) by the
// measured steps alone: what a replay of the stream starts from.
std::map<node_t, Rigid3d> ChainedValues(const std::vector<Arrival>& arrivals, const std::vector<Rigid3d>& gt) {
  std::map<node_t, Rigid3d> values;
  Rigid3d x = gt.empty() ? Rigid3d() : gt[0];
  for (size_t v = 0; v < arrivals.size(); ++v) {
    if (v > 0) x = x * arrivals[v].step;
    values[arrivals[v].id] = x;
  }
  return values;
}

// The stopping rules of both solvers in every comparison with Ceres (200 iterations, function
// 1e-6, gradient 1e-10, parameter 1e-8).
PoseGraphOptimizerOptions CeresStoppingRules() {
  PoseGraphOptimizerOptions o;
  o.max_iterations = 200;
  o.function_tolerance = 1e-6;
  o.gradient_tolerance = 1e-10;
  o.parameter_tolerance = 1e-8;
  return o;
}

// Ceres' pose_graph_3d residual with W = L^T (correct weighting), written from its definition.
struct CeresEdgeError {
  CeresEdgeError(const Rigid3d& a_from_b, const Matrix6d& W)
      : t_ab(a_from_b.translation()), q_ab(a_from_b.rotation().quaternion()), W(W) {}
  template <typename T>
  bool operator()(const T* pa, const T* qa, const T* pb, const T* qb, T* residual) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> p_a(pa), p_b(pb);
    const Eigen::Map<const Eigen::Quaternion<T>> q_a(qa), q_b(qb);
    const Eigen::Quaternion<T> q_a_inv = q_a.conjugate();
    const Eigen::Quaternion<T> q_rel = q_a_inv * q_b;
    const Eigen::Matrix<T, 3, 1> p_rel = q_a_inv * (p_b - p_a);
    const Eigen::Quaternion<T> dq = q_ab.template cast<T>() * q_rel.conjugate();
    Eigen::Matrix<T, 6, 1> e;
    e.template head<3>() = p_rel - t_ab.template cast<T>();
    e.template tail<3>() = T(2.0) * dq.vec();
    Eigen::Map<Eigen::Matrix<T, 6, 1>> r(residual);
    r = W.template cast<T>() * e;
    return true;
  }
  Eigen::Vector3d t_ab;
  Eigen::Quaterniond q_ab;
  Matrix6d W;
};

struct CeresResult {
  double cost = 0.0, seconds = 0.0;
  int iterations = 0;
};

// Ceres with SPARSE_NORMAL_CHOLESKY (SuiteSparse) on the g2o graph; huber: Ceres' HuberLoss(1.345)
// on every edge, which is gtsam's Huber on the whitened norm (1/2 u^2, then k u - k^2 / 2).
CeresResult SolveWithCeres(const G2oGraph& g2o, bool huber = false) {
  std::map<node_t, Eigen::Vector3d> p;
  std::map<node_t, Eigen::Quaterniond> q;
  for (const G2oVertex& v : g2o.vertices) {
    p[v.id] = v.world_from_node.translation();
    q[v.id] = v.world_from_node.rotation().quaternion();
  }
  ceres::Problem problem;
  ceres::Manifold* manifold = new ceres::EigenQuaternionManifold;
  for (const G2oEdge& e : g2o.edges) {
    const Matrix6d W = Eigen::LLT<Matrix6d>(e.information).matrixL().transpose();
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<CeresEdgeError, 6, 3, 4, 3, 4>(new CeresEdgeError(e.a_from_b, W)),
        huber ? new ceres::HuberLoss(RobustKernel::Huber().k) : nullptr, p[e.a].data(), q[e.a].coeffs().data(),
        p[e.b].data(), q[e.b].coeffs().data());
    problem.SetManifold(q[e.a].coeffs().data(), manifold);
    problem.SetManifold(q[e.b].coeffs().data(), manifold);
  }
  const node_t fixed = LowestVertexId(g2o);
  problem.SetParameterBlockConstant(p[fixed].data());
  problem.SetParameterBlockConstant(q[fixed].coeffs().data());
  ceres::Solver::Options options;
  const PoseGraphOptimizerOptions rules = CeresStoppingRules();
  options.max_num_iterations = rules.max_iterations;
  options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  options.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  options.function_tolerance = rules.function_tolerance;
  options.gradient_tolerance = rules.gradient_tolerance;
  options.parameter_tolerance = rules.parameter_tolerance;
  options.initial_trust_region_radius = 1e4;
  options.num_threads = 1;
  options.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  const Timer timer;
  ceres::Solve(options, &problem, &summary);
  return {summary.final_cost, timer.ElapsedSeconds(), static_cast<int>(summary.iterations.size()) - 1};
}

// The robustness curve: the generated stream at each outlier rate, without and with false loop
// closures, each fed unpaced through the online optimizer and finalised.
nlohmann::ordered_json RobustnessSweep(const std::vector<Rigid3d>& gt, const BenchPgoOptions& o) {
  nlohmann::ordered_json rows = nlohmann::ordered_json::array();
  const std::vector<int> false_loop_counts = o.false_loops > 0 ? std::vector<int>{0, o.false_loops} : std::vector<int>{0};
  const size_t total = o.robustness_rates.size() * false_loop_counts.size();
  const Timer timer;
  for (const double rate : o.robustness_rates) {
    for (const int false_loops : false_loop_counts) {
      BenchPgoOptions ro = o;
      ro.outlier_rate = rate;
      int loops = 0, outliers = 0;
      std::vector<Arrival> arrivals = GenerateStream(gt, ro, &loops, &outliers);
      const int injected = false_loops > 0 ? InjectFalseLoops(gt, ro, false_loops, &arrivals) : 0;
      nlohmann::ordered_json r = RunStream(arrivals, gt, ro, 0.0, nullptr, loops + injected, outliers,
                                           /*batch_reference=*/false);
      nlohmann::ordered_json row;
      row["outlier_rate"] = rate;
      row["false_loops"] = injected;
      row["outlier_edges"] = outliers;
      row["loop_edges"] = loops;
      for (const char* key : {"ate_chain_m", "ate_online_m", "ate_final_m", "final_cost", "finalize_s",
                              "finalize_iterations", "update_ms_median", "update_ms_p99", "ate_final_rejection_m",
                              "rejected_factors", "rejection_finalize_s"}) {
        if (r.contains(key)) row[key] = r[key];
      }
      rows.push_back(row);
      const double elapsed = timer.ElapsedSeconds();
      std::printf("scal3r bench pgo: robustness %zu/%zu (outliers %.0f %%, %d false loops): online ATE %.3f m, "
                  "final %.3f m [%.0f s, ETA %.0f s]\n",
                  rows.size(), total, 100.0 * rate, injected, row["ate_online_m"].get<double>(),
                  row["ate_final_m"].get<double>(), elapsed,
                  elapsed / static_cast<double>(rows.size()) * static_cast<double>(total - rows.size()));
      std::fflush(stdout);
    }
  }
  return rows;
}

}  // namespace

int BenchPgo(const BenchPgoOptions& o) {
  SCAL3R_THROW_CHECK(o.k >= 1 && o.outlier_rate >= 0.0 && o.outlier_rate < 1.0)
      << "--k must be >= 1 and --outlier-rate in [0, 1)";
  nlohmann::ordered_json json;
  // Nothing else here uses BLAS: CHOLMOD's (and Ceres') small BLAS calls run on this thread alone.
  json["openblas_threads_before"] = SetOpenBlasThreads(1);
  std::vector<Rigid3d> gt;
  if (!o.skip_stream && !o.gt.empty() && (o.stream.empty() || std::filesystem::exists(o.gt))) {
    for (const Eigen::Matrix4d& m : ReadKittiTrajectory(o.gt).world_from_cam) gt.push_back(Rigid3d::FromMatrix(m));
  }
  std::vector<Arrival> arrivals;
  int loops = 0, outliers = 0;
  if (o.skip_stream) {
    // only the graphs below
  } else if (!o.stream.empty()) {
    arrivals = ArrivalsFromG2o(ReadG2o(o.stream), gt.size());
  } else {
    SCAL3R_THROW_CHECK(!gt.empty()) << "no ground truth trajectory for the stream (--gt)";
    if (o.max_frames > 0 && gt.size() > static_cast<size_t>(o.max_frames)) gt.resize(static_cast<size_t>(o.max_frames));
    arrivals = GenerateStream(gt, o, &loops, &outliers);
  }
  if (!o.skip_stream) {
    SmootherSamples smoother;
    if (o.smoother_every > 0 && !gt.empty()) {
      std::printf("scal3r bench pgo: the exact-incremental smoother every %d frames ...\n", o.smoother_every);
      std::fflush(stdout);
      smoother = ExactIncrementalSmoother(arrivals, gt, o.smoother_every);
      json["smoother"] = {{"every", o.smoother_every}, {"solves", smoother.solves}, {"seconds", smoother.seconds},
                          {"what", "at every N-th frame the whole graph so far solved to convergence (LM, function "
                                   "tolerance 1e-8, <= 30 iterations), warm-started; offline"}};
    }
    const SmootherSamples* samples = smoother.solves > 0 ? &smoother : nullptr;
    json["stream"] = RunStream(arrivals, gt, o, 0.0, samples, loops, outliers);
    for (const double fps : o.fps) {
      std::printf("scal3r bench pgo: the stream paced at %g frames/s (%.0f s) ...\n", fps,
                  static_cast<double>(arrivals.size()) / fps);
      std::fflush(stdout);
      json["paced"].push_back(RunStream(arrivals, gt, o, fps, samples, loops, outliers));
    }
  }
  if (!o.skip_stream && !o.robustness_rates.empty()) {
    SCAL3R_THROW_CHECK(o.stream.empty()) << "--robustness generates its streams: not with --stream";
    json["robustness"] = RobustnessSweep(gt, o);
  }
  if (!o.skip_stream && !o.write_g2o.empty() && o.stream.empty()) {
    WriteG2o(o.write_g2o, ToG2o(arrivals, ChainedValues(arrivals, gt)));
  }
  if (!o.skip_stream && o.compare_ceres) {
    // The stream's graph in the g2o form (Ceres' residual) with Huber on every edge, from the
    // chained insertion values, solved by ours and by Ceres with the same stopping rules.
    const G2oGraph g2o = ToG2o(arrivals, ChainedValues(arrivals, gt));
    G2oPoseGraphOptions go;
    go.robust = RobustKernel::Huber();
    PoseGraph graph = PoseGraphFromG2o(g2o, go);
    std::printf("scal3r bench pgo: the stream's graph with Huber, ours and Ceres ...\n");
    std::fflush(stdout);
    const auto ours = PoseGraphOptimizer(CeresStoppingRules()).Optimize(&graph, {LowestVertexId(g2o)});
    const CeresResult ceres = SolveWithCeres(g2o, /*huber=*/true);
    json["stream_graph_vs_ceres"] = {
        {"ours_cost", ours.final_cost}, {"ours_s", ours.seconds}, {"ours_iterations", ours.iterations},
        {"ceres_cost", ceres.cost}, {"ceres_s", ceres.seconds}, {"ceres_iterations", ceres.iterations}};
  }
  if (!o.skip_stream) {
    const auto& s = json["stream"];
    std::printf("scal3r bench pgo: %s\n", o.stream.empty() ? ("stream from " + o.gt).c_str() : o.stream.c_str());
    std::printf("  %d views, %d edges (%d loop, %d outliers), K = %d\n", s["frames"].get<int>(),
                s["edges"].get<int>(), loops, outliers, o.k);
    std::printf("  final cost %.10g  batch optimum %.10g  (relative difference %.2e, batch solve %.2f s, %d "
                "iterations; the batch starts from the ground truth when one is given)\n",
                s["final_cost"].get<double>(), s["batch_cost"].get<double>(),
                std::abs(s["final_cost"].get<double>() - s["batch_cost"].get<double>()) /
                    s["batch_cost"].get<double>(),
                s["batch_s"].get<double>(), s["batch_iterations"].get<int>());
    std::printf("  finalize: %d iterations in %.2f s; within 1e-6 of the optimum after %d, within 1e-8 after %d\n",
                s["finalize_iterations"].get<int>(), s["finalize_s"].get<double>(),
                s["finalize_iterations_to_1e-6"].get<int>(), s["finalize_iterations_to_1e-8"].get<int>());
    const auto& bd = s["batch_breakdown_s"];
    std::printf("  batch step: %.1f ms per LM iteration (setup %.3f s once; per iteration: linearize + assemble "
                "%.1f ms, factorize + solve %.1f ms, retract + cost %.1f ms)\n",
                s["batch_ms_per_iteration"].get<double>(), bd["setup"].get<double>(),
                1e3 * bd["linearize"].get<double>() / std::max(1, s["batch_iterations"].get<int>()),
                1e3 * bd["factorize"].get<double>() / std::max(1, s["batch_iterations"].get<int>()),
                1e3 * bd["evaluate"].get<double>() / std::max(1, s["batch_iterations"].get<int>()));
    if (s.contains("ate_online_m")) {
      std::printf("  ATE (SE3-aligned RMSE): chain %.3f m, final %.3f m, batch from the insertion values %.3f m\n",
                  s["ate_chain_m"].get<double>(), s["ate_final_m"].get<double>(),
                  s["ate_batch_from_insertion_values_m"].get<double>());
    }
    if (json.contains("smoother")) {
      std::printf("  exact-incremental smoother: %d solves (every %d frames, offline, %.1f s), ATE at those "
                  "frames %.3f m\n",
                  json["smoother"]["solves"].get<int>(), o.smoother_every, json["smoother"]["seconds"].get<double>(),
                  s["ate_smoother_at_samples_m"].get<double>());
    }
    if (json.contains("stream_graph_vs_ceres")) {
      const auto& c = json["stream_graph_vs_ceres"];
      std::printf("  the stream's graph (g2o residual, Huber), same stopping rules: ours cost %.10g in %.2f s (%d "
                  "iterations, %.1f ms each), Ceres cost %.10g in %.2f s (%d iterations, %.1f ms each): %.2fx\n",
                  c["ours_cost"].get<double>(), c["ours_s"].get<double>(), c["ours_iterations"].get<int>(),
                  1e3 * c["ours_s"].get<double>() / std::max(1, c["ours_iterations"].get<int>()),
                  c["ceres_cost"].get<double>(), c["ceres_s"].get<double>(), c["ceres_iterations"].get<int>(),
                  1e3 * c["ceres_s"].get<double>() / std::max(1, c["ceres_iterations"].get<int>()),
                  c["ceres_s"].get<double>() / c["ours_s"].get<double>());
    }
    std::printf("  %-9s %13s %13s %10s %12s %10s %10s %8s %11s\n", "pacing", "online ATE m", "at samples m",
                "/ smoother", "median ms", "p99 ms", "max ms", "solves", "finalize s");
    std::vector<const nlohmann::ordered_json*> rows = {&s};
    if (json.contains("paced")) {
      for (const auto& p : json["paced"]) rows.push_back(&p);
    }
    for (const nlohmann::ordered_json* r : rows) {
      const double fps = (*r)["fps"].get<double>();
      char pacing[32];
      std::snprintf(pacing, sizeof(pacing), fps > 0 ? "%g fps" : "unpaced", fps);
      std::printf("  %-9s %13.3f %13.3f %10.3f %12.3f %10.3f %10.1f %8d %11.2f\n", pacing,
                  r->value("ate_online_m", -1.0), r->value("ate_online_at_samples_m", -1.0),
                  r->value("online_over_smoother", -1.0), (*r)["update_ms_median"].get<double>(),
                  (*r)["update_ms_p99"].get<double>(), (*r)["update_ms_max"].get<double>(),
                  (*r)["global_solves_applied"].get<int>(), (*r)["finalize_s"].get<double>());
    }
  }
  if (json.contains("robustness")) {
    std::printf("  robustness (unpaced, finalised; with rejection: factors above %g left out):\n  %-9s %11s %10s %13s "
                "%11s %11s %16s %9s\n", o.reject_above, "outliers", "false loops", "chain ATE", "online ATE m",
                "final ATE m", "finalize s", "with rejection m", "rejected");
    for (const auto& r : json["robustness"]) {
      std::printf("  %7.0f %% %11d %10.3f %13.3f %11.3f %11.2f %16.3f %9d\n", 100.0 * r["outlier_rate"].get<double>(),
                  r["false_loops"].get<int>(), r["ate_chain_m"].get<double>(), r["ate_online_m"].get<double>(),
                  r["ate_final_m"].get<double>(), r["finalize_s"].get<double>(), r.value("ate_final_rejection_m", -1.0),
                  r.value("rejected_factors", 0));
    }
  }
  if (!o.posegraphs.empty() && std::filesystem::exists(o.posegraphs)) {
    std::printf("  %-16s %16s %9s %16s %9s %8s\n", "graph", "ours_cost", "ours_s", "ceres_cost",
                "ceres_s", "speedup");
    std::vector<std::filesystem::path> files;
    for (const auto& entry : std::filesystem::directory_iterator(o.posegraphs)) {
      if (entry.path().extension() == ".g2o") files.push_back(entry.path());
    }
    std::sort(files.begin(), files.end());
    for (const auto& file : files) {
      const G2oGraph g2o = ReadG2o(file);
      PoseGraph graph = PoseGraphFromG2o(g2o, G2oPoseGraphOptions());
      const auto ours = PoseGraphOptimizer(CeresStoppingRules()).Optimize(&graph, {LowestVertexId(g2o)});
      const CeresResult ceres = SolveWithCeres(g2o);
      const double ceres_cost = ceres.cost, ceres_s = ceres.seconds;
      const std::string name = file.stem().string();
      std::printf("  %-16s %16.10g %9.3f %16.10g %9.3f %7.2fx\n", name.c_str(), ours.final_cost,
                  ours.seconds, ceres_cost, ceres_s, ceres_s / ours.seconds);
      json["graphs"][name] = {{"ours_cost", ours.final_cost}, {"ours_s", ours.seconds},
                              {"ceres_cost", ceres_cost}, {"ceres_s", ceres_s}};
    }
  }
  if (!o.json.empty()) WriteFileAtomically(o.json, json.dump(2) + "\n");
  return 0;
}

}  // namespace scal3r
