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
