#include "scal3r/backend/pose_graph_optimizer.h"

#include <random>

#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"

namespace scal3r {
namespace {

using testing::LieGroupNear;

// A loop of n poses with exact (or noisy) between measurements, node 0 fixed.
PoseGraph LoopGraph(std::mt19937& rng, int n, double noise, std::vector<Rigid3d>* truth) {
  truth->clear();
  Rigid3d pose;
  for (int i = 0; i < n; ++i) {
    truth->push_back(pose);
    pose = pose * Rigid3d::Exp(testing::RandomTangent<Rigid3d>(rng, 0.3));
  }
  PoseGraph graph;
  for (int i = 0; i < n; ++i) {
    // Initial values: the truth perturbed.
    graph.SetNode(i, (*truth)[static_cast<size_t>(i)] *
                         Rigid3d::Exp(i == 0 ? Vector6d::Zero() : testing::RandomTangent<Rigid3d>(rng, 0.2)));
  }
  const auto add = [&](int a, int b) {
    PoseGraphFactor f;
    f.a = a;
    f.b = b;
    f.measured = (*truth)[static_cast<size_t>(a)].Between((*truth)[static_cast<size_t>(b)]) *
                 Rigid3d::Exp(testing::RandomTangent<Rigid3d>(rng, noise));
    f.sqrt_information = PoseGraphFactor::SqrtInformationFromSigmas(Vector6d::Constant(0.1));
    graph.AddFactor(f);
  };
  for (int i = 0; i + 1 < n; ++i) add(i, i + 1);
  add(n - 1, 0);
  for (int i = 0; i + 3 < n; i += 3) add(i, i + 3);
  return graph;
}

TEST(PoseGraphOptimizer, RecoversExactGraph) {
  std::mt19937 rng(23);
  std::vector<Rigid3d> truth;
  for (int dense_limit : {0, 1000}) {  // sparse and dense paths
    PoseGraph graph = LoopGraph(rng, 30, 0.0, &truth);
    PoseGraphOptimizerOptions options;
    options.dense_max_nodes = dense_limit;
    const PoseGraphOptimizerSummary s = PoseGraphOptimizer(options).Optimize(&graph, {0});
    EXPECT_TRUE(s.converged) << s.message;
    EXPECT_LT(s.final_cost, 1e-12);
    EXPECT_GT(s.initial_cost, 1.0);
    for (int i = 0; i < 30; ++i) EXPECT_THAT(graph.node(i), LieGroupNear(truth[static_cast<size_t>(i)], 1e-6));
  }
}

// LoopGraph's factors made harder: Huber on every third, a full (upper-triangular) square-root
// information on every fifth, and every fiftieth a gross outlier.
PoseGraph Harder(const PoseGraph& graph, std::mt19937& rng) {
  PoseGraph out;
  for (const auto& [id, x] : graph.nodes()) out.SetNode(id, x);
  size_t k = 0;
  for (PoseGraphFactor f : graph.factors()) {
    if (k % 3 == 0) f.robust = RobustKernel::Huber();
    if (k % 5 == 0) {
      Matrix6d W = f.sqrt_information;
      for (int r = 0; r < 6; ++r) {
        for (int c = r + 1; c < 6; ++c) W(r, c) = 2.0 * std::uniform_real_distribution<double>(-1.0, 1.0)(rng);
      }
      f.sqrt_information = W;
    }
    if (k % 50 == 0) {
      f.measured = f.measured * Rigid3d::Exp(testing::RandomTangent<Rigid3d>(rng, 1.0));
      f.robust = RobustKernel::Huber();
    }
    out.AddFactor(f);
    ++k;
  }
  return out;
}

// Solves a copy of `start` (node 0 fixed) into *solved.
PoseGraphOptimizerSummary SolveCopy(const PoseGraph& start, const PoseGraphOptimizerOptions& options,
                                    PoseGraph* solved) {
  *solved = start;
  return PoseGraphOptimizer(options).Optimize(solved, {0});
}

TEST(PoseGraphOptimizer, SparseAndDensePathsAgree) {
  // The sparse path assembles the normal equations in a block ordering of its own (blocks
  // stored transposed where the order swaps them): it must solve the same problem as the dense
  // one, step for step.
  std::mt19937 rng(26);
  std::vector<Rigid3d> truth;
  const PoseGraph start = Harder(LoopGraph(rng, 150, 0.02, &truth), rng);
  PoseGraphOptimizerOptions sparse_options;
  sparse_options.max_iterations = 8;
  sparse_options.dense_max_nodes = 0;
  PoseGraphOptimizerOptions dense_options = sparse_options;
  dense_options.dense_max_nodes = 1000;
  PoseGraph sparse, dense;
  const PoseGraphOptimizerSummary s = SolveCopy(start, sparse_options, &sparse);
  const PoseGraphOptimizerSummary d = SolveCopy(start, dense_options, &dense);
  ASSERT_EQ(s.cost_history.size(), d.cost_history.size());
  EXPECT_LT(s.final_cost, 0.5 * s.initial_cost);
  for (size_t k = 0; k < s.cost_history.size(); ++k) {
    EXPECT_NEAR(s.cost_history[k], d.cost_history[k], 1e-9 * d.cost_history[k]) << "iteration " << k;
  }
  for (const auto& [id, x] : dense.nodes()) EXPECT_THAT(sparse.node(id), LieGroupNear(x, 1e-7)) << id;
}

TEST(PoseGraphOptimizer, LargeProblemsGiveTheSameResultOnOneOrTwoThreads) {
  // >= 2048 factors: linearised and costed in two fixed parts, so the thread count changes no bit.
  std::mt19937 rng(27);
  std::vector<Rigid3d> truth;
  const PoseGraph start = Harder(LoopGraph(rng, 1600, 0.02, &truth), rng);
  ASSERT_GE(start.factors().size(), 2048u);
  PoseGraphOptimizerOptions one_thread;
  one_thread.max_iterations = 6;
  one_thread.num_threads = 1;
  PoseGraphOptimizerOptions two_threads = one_thread;
  two_threads.num_threads = 2;
  PoseGraph one, two;
  const PoseGraphOptimizerSummary s1 = SolveCopy(start, one_thread, &one);
  const PoseGraphOptimizerSummary s2 = SolveCopy(start, two_threads, &two);
  EXPECT_EQ(s1.cost_history, s2.cost_history);
  EXPECT_LT(s1.final_cost, 0.5 * s1.initial_cost);
  for (const auto& [id, x] : one.nodes()) {
    ASSERT_EQ(x.ToMatrix(), two.node(id).ToMatrix()) << "node " << id;
  }
  // The cost the two parts sum is the graph's cost.
  EXPECT_NEAR(s1.final_cost, one.Cost(), 1e-9 * s1.final_cost);
}

TEST(PoseGraphOptimizer, RejectionLeavesOutTheGrossOutliers) {
  // A chain with edges to the 4 previous poses, exact except three gross outliers, Huber on every
  // factor: Huber alone is pulled off the truth; rejecting what stays above its threshold after
  // convergence leaves out exactly the three and recovers the truth.
  std::mt19937 rng(28);
  std::vector<Rigid3d> truth;
  Rigid3d pose;
  PoseGraph start;
  for (int i = 0; i < 60; ++i) {
    truth.push_back(pose);
    start.SetNode(i, pose * Rigid3d::Exp(i == 0 ? Vector6d::Zero() : testing::RandomTangent<Rigid3d>(rng, 0.05)));
    pose = pose * Rigid3d::Exp(testing::RandomTangent<Rigid3d>(rng, 0.3));
  }
  int k = 0;
  for (int b = 1; b < 60; ++b) {
    for (int a = std::max(0, b - 4); a < b; ++a, ++k) {
      PoseGraphFactor f;
      f.a = a;
      f.b = b;
      f.measured = truth[static_cast<size_t>(a)].Between(truth[static_cast<size_t>(b)]);
      if (k == 20 || k == 101 || k == 180) {
        f.measured = f.measured * Rigid3d(SO3d::Exp(Eigen::Vector3d(0.3, -0.2, 0.1)), Eigen::Vector3d(2.0, -1.0, 0.5));
      }
      f.sqrt_information = PoseGraphFactor::SqrtInformationFromSigmas(Vector6d::Constant(0.1));
      f.robust = RobustKernel::Huber();
      start.AddFactor(f);
    }
  }
  PoseGraphOptimizerOptions huber;
  PoseGraphOptimizerOptions rejecting = huber;
  rejecting.reject_above = RobustKernel::Huber().k;
  PoseGraph huber_only, rejected;
  const PoseGraphOptimizerSummary h = SolveCopy(start, huber, &huber_only);
  const PoseGraphOptimizerSummary r = SolveCopy(start, rejecting, &rejected);
  EXPECT_EQ(h.rejected_factors, 0);
  EXPECT_EQ(r.rejected_factors, 3);
  EXPECT_TRUE(r.converged) << r.message;
  EXPECT_LT(r.final_cost, 1e-10);  // the factors kept are exact
  double huber_error = 0.0;
  for (int i = 0; i < 60; ++i) {
    EXPECT_THAT(rejected.node(i), LieGroupNear(truth[static_cast<size_t>(i)], 1e-6)) << i;
    huber_error = std::max(huber_error, (huber_only.node(i).translation() - truth[static_cast<size_t>(i)].translation()).norm());
  }
  EXPECT_GT(huber_error, 1e-3);
}

TEST(PoseGraphOptimizer, NoisyGraphReachesAStationaryPoint) {
  std::mt19937 rng(24);
  std::vector<Rigid3d> truth;
  PoseGraph sparse = LoopGraph(rng, 40, 0.02, &truth);
  PoseGraph dense = sparse;
  PoseGraphOptimizerOptions options;
  options.dense_max_nodes = 0;
  const auto s = PoseGraphOptimizer(options).Optimize(&sparse, {0});
  options.dense_max_nodes = 1000;
  const auto d = PoseGraphOptimizer(options).Optimize(&dense, {0});
  EXPECT_NEAR(s.final_cost, d.final_cost, 1e-9 * d.final_cost);
  // The cost history: the initial cost, one entry per iteration, never rising, the final cost
  // last; and the time split covers no more than the solve.
  for (const auto* summary : {&s, &d}) {
    ASSERT_EQ(summary->cost_history.size(), static_cast<size_t>(summary->iterations) + 1);
    EXPECT_EQ(summary->cost_history.front(), summary->initial_cost);
    EXPECT_EQ(summary->cost_history.back(), summary->final_cost);
    for (size_t k = 1; k < summary->cost_history.size(); ++k) {
      EXPECT_LE(summary->cost_history[k], summary->cost_history[k - 1]);
    }
    EXPECT_GT(summary->factorize_s, 0.0);
    EXPECT_LE(summary->setup_s + summary->linearize_s + summary->factorize_s + summary->evaluate_s,
              summary->seconds);
  }
  EXPECT_GT(s.initial_cost, s.final_cost);
  // Any small move of a free node raises the cost.
  for (node_t id : {5, 17, 39}) {
    for (int k = 0; k < 6; ++k) {
      Vector6d delta = Vector6d::Zero();
      delta(k) = 1e-4;
      PoseGraph moved = sparse;
      moved.SetNode(id, sparse.node(id) * Rigid3d::Exp(delta));
      EXPECT_GE(moved.Cost(), s.final_cost - 1e-12);
    }
  }
  EXPECT_EQ(sparse.node(0).translation(), truth[0].translation());  // fixed node untouched
}

TEST(PoseGraphOptimizer, HuberDownWeightsAnOutlier) {
  std::mt19937 rng(25);
  std::vector<Rigid3d> truth;
  PoseGraph plain = LoopGraph(rng, 20, 0.0, &truth);
  // Replace one loop edge with a gross outlier.
  PoseGraphFactor outlier;
  outlier.a = 2;
  outlier.b = 12;
  outlier.measured = Rigid3d(SO3d::Exp(Eigen::Vector3d(1.0, 0.5, 0.0)), Eigen::Vector3d(5, -3, 2));
  outlier.sqrt_information = PoseGraphFactor::SqrtInformationFromSigmas(Vector6d::Constant(0.1));
  PoseGraph robust = plain;
  plain.AddFactor(outlier);
  outlier.robust = RobustKernel::Huber();
  robust.AddFactor(outlier);
  PoseGraphOptimizer optimizer{PoseGraphOptimizerOptions()};
  optimizer.Optimize(&plain, {0});
  optimizer.Optimize(&robust, {0});
  const auto error = [&](const PoseGraph& g) {
    double sum = 0.0;
    for (int i = 0; i < 20; ++i) sum += (g.node(i).translation() - truth[static_cast<size_t>(i)].translation()).norm();
    return sum;
  };
  EXPECT_LT(error(robust), 0.5 * error(plain));
}

TEST(PoseGraphOptimizer, SubsetKeepsOtherNodesFixed) {
  std::mt19937 rng(26);
  std::vector<Rigid3d> truth;
  PoseGraph graph = LoopGraph(rng, 15, 0.0, &truth);
  std::vector<const PoseGraphFactor*> factors;
  for (const auto& f : graph.factors()) factors.push_back(&f);
  std::map<node_t, Rigid3d> values = graph.nodes();
  const std::map<node_t, Rigid3d> before = values;
  PoseGraphOptimizer(PoseGraphOptimizerOptions()).Optimize(&values, factors, {10, 11, 12});
  for (const auto& [id, x] : before) {
    if (id < 10 || id > 12) {
      EXPECT_EQ(values.at(id).translation(), x.translation()) << id;
    }
  }
  EXPECT_NE(values.at(11).translation(), before.at(11).translation());
}

}  // namespace
}  // namespace scal3r
