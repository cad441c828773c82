#include "scal3r/backend/online_pose_graph.h"

#include <random>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>

#include "scal3r/backend/scal3r_factors.h"
#include "scal3r/geometry/lie_group_test_utils.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

// A circle driven twice: K = 4 noisy relative poses per frame, loop edges on the second lap.
struct Stream {
  std::vector<Rigid3d> truth;
  std::vector<std::vector<PoseGraphFactor>> factors;  // per frame
  std::vector<Rigid3d> measured_step;                 // frame t from t-1 (for chaining)
};

Stream MakeStream(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 1.0);
  Stream s;
  for (int t = 0; t < n; ++t) {
    const double angle = 2.0 * M_PI * t / (n / 2.0);
    s.truth.push_back(Rigid3d(SO3d::Exp(Eigen::Vector3d(0, 0, angle)),
                              Eigen::Vector3d(10 * std::cos(angle), 10 * std::sin(angle), 0.01 * t)));
  }
  const auto measure = [&](int r, int t) {
    Vector6d xi;
    for (int k = 0; k < 6; ++k) xi(k) = noise(rng) * (k < 3 ? 0.003 : 0.03);
    return (s.truth[static_cast<size_t>(t)].Inverse() * s.truth[static_cast<size_t>(r)]) * Rigid3d::Exp(xi);
  };
  s.factors.resize(static_cast<size_t>(n));
  s.measured_step.resize(static_cast<size_t>(n));
  s.factors[0].push_back(AnchorPrior(0, s.truth[0]));
  for (int t = 1; t < n; ++t) {
    for (int r = std::max(0, t - 4); r < t; ++r) {
      const Rigid3d cur_from_ref = measure(r, t);
      if (r == t - 1) s.measured_step[static_cast<size_t>(t)] = cur_from_ref;
      s.factors[static_cast<size_t>(t)].push_back(RelativePoseFactor(r, t, cur_from_ref));
    }
    if (t >= n / 2 && t % 5 == 0) {
      const auto loop = LoopFactor(t - n / 2, t, measure(t - n / 2, t));
      if (loop) s.factors[static_cast<size_t>(t)].push_back(*loop);
    }
  }
  return s;
}

double MeanError(const std::map<node_t, Rigid3d>& values, const Stream& s) {
  double sum = 0.0;
  for (const auto& [id, x] : values) sum += (x.translation() - s.truth[static_cast<size_t>(id)].translation()).norm();
  return sum / static_cast<double>(values.size());
}

void RunStream(bool background) {
  const int n = 200;
  const Stream s = MakeStream(n, 41);
  OnlinePoseGraphOptions options;
  options.background = background;
  options.loop_gap = 20;
  OnlinePoseGraph online(options);
  std::vector<Rigid3d> chain;
  double online_error = 0.0;
  for (int t = 0; t < n; ++t) {
    const Rigid3d initial = t == 0 ? s.truth[0] : online.Estimate(t - 1) * s.measured_step[static_cast<size_t>(t)].Inverse();
    chain.push_back(t == 0 ? s.truth[0] : chain.back() * s.measured_step[static_cast<size_t>(t)].Inverse());
    online.Update(t, initial, s.factors[static_cast<size_t>(t)]);
    online_error += (online.Estimate(t).translation() - s.truth[static_cast<size_t>(t)].translation()).norm();
  }
  double chain_error = 0.0;
  for (int t = 0; t < n; ++t) chain_error += (chain[static_cast<size_t>(t)].translation() - s.truth[static_cast<size_t>(t)].translation()).norm();
  EXPECT_LT(online_error, 0.5 * chain_error);

  const PoseGraphOptimizerSummary final_summary = online.Finalize();
  EXPECT_TRUE(final_summary.converged) << final_summary.message;
  // Finalize reaches the batch optimum of the same graph from the chained start.
  PoseGraph batch = online.ToPoseGraph();
  for (int t = 0; t < n; ++t) batch.SetNode(t, chain[static_cast<size_t>(t)]);
  const auto batch_summary = PoseGraphOptimizer(PoseGraphOptimizerOptions()).Optimize(&batch, {0});
  EXPECT_NEAR(final_summary.final_cost, batch_summary.final_cost, 1e-6 * batch_summary.final_cost);
  EXPECT_NEAR(online.Cost(), final_summary.final_cost, 1e-9 * final_summary.final_cost);
  EXPECT_LT(MeanError(online.estimates(), s), 0.5);
  EXPECT_GE(online.num_global_solves_applied(), background ? 0 : 1);
}

TEST(OnlinePoseGraph, SynchronousGlobalSolves) { RunStream(false); }
TEST(OnlinePoseGraph, BackgroundGlobalSolves) { RunStream(true); }

TEST(OnlinePoseGraph, EveryBackgroundSolveLandsWhileLoopsKeepArriving) {
  // Loop edges every 5 frames on the second lap, an update every millisecond, far more often than
  // a global solve of ~5,000 factors takes: most solves finish after a newer loop. Each still lands
  // (the loops it missed spread again over its result), none is dropped.
  const int n = 1200;
  const Stream s = MakeStream(n, 43);
  OnlinePoseGraphOptions options;
  options.loop_gap = 20;
  OnlinePoseGraph online(options);
  int scheduled = 0, applied_during = 0;
  double online_error = 0.0, chain_error = 0.0;
  Rigid3d chain = s.truth[0];
  for (int t = 0; t < n; ++t) {
    const Rigid3d step = t == 0 ? Rigid3d() : s.measured_step[static_cast<size_t>(t)].Inverse();
    const Rigid3d initial = t == 0 ? s.truth[0] : online.Estimate(t - 1) * step;
    if (t > 0) chain = chain * step;
    const OnlineUpdateResult r = online.Update(t, initial, s.factors[static_cast<size_t>(t)]);
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    scheduled += r.global_scheduled ? 1 : 0;
    applied_during += r.global_applied ? 1 : 0;
    online_error += (online.Estimate(t).translation() - s.truth[static_cast<size_t>(t)].translation()).norm();
    chain_error += (chain.translation() - s.truth[static_cast<size_t>(t)].translation()).norm();
  }
  EXPECT_GE(scheduled, 3);
  EXPECT_GE(applied_during, scheduled - 1);  // all but the one still running
  EXPECT_LT(online_error, 0.5 * chain_error);
  online.Finalize();
  EXPECT_EQ(online.num_global_solves_applied(), scheduled);
  EXPECT_LT(MeanError(online.estimates(), s), 0.5);
}

TEST(OnlinePoseGraph, QueuesFactorsAndAddsWeakPriors) {
  OnlinePoseGraphOptions options;
  options.background = false;
  OnlinePoseGraph online(options);
  online.Update(0, Rigid3d(), {AnchorPrior(0, Rigid3d())});
  // Node 2's factor to node 1 arrives before node 1 exists.
  const Rigid3d step(SO3d(), Eigen::Vector3d(1, 0, 0));
  const auto r1 = online.Update(2, Rigid3d(SO3d(), Eigen::Vector3d(2, 0, 0)),
                                {RelativePoseFactor(1, 2, step.Inverse())});
  EXPECT_EQ(r1.factors_added, 1);  // only the weak prior: the edge waits for node 1
  const auto r2 = online.Update(1, Rigid3d(SO3d(), Eigen::Vector3d(1, 0, 0)),
                                {RelativePoseFactor(0, 1, step.Inverse())});
  EXPECT_EQ(r2.factors_added, 2);  // its own edge and the queued one
  EXPECT_EQ(online.num_factors(), 4u);
  EXPECT_THROW(online.Update(1, Rigid3d(), {}), Error);
}

// A retired node's factors, re-expressed on its anchor, are the same functions of the poses when
// the node is held at anchor * offset: for both orientations, any poses, the robust kernel on.
TEST(OnlinePoseGraph, RetiredFactorsKeepTheirCostUnderTheRigidAttachment) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 1.0);
  const auto random_pose = [&](double scale) {
    Vector6d xi;
    for (int k = 0; k < 6; ++k) xi(k) = scale * n(rng);
    return Rigid3d::Exp(xi);
  };
  OnlinePoseGraphOptions options;
  options.background = false;
  options.window_size = 1;
  options.weak_prior_for_isolated_nodes = false;
  OnlinePoseGraph g(options);
  const Rigid3d x0 = random_pose(1.0), x1 = random_pose(1.0), x2 = random_pose(1.0), x3 = random_pose(1.0);
  PoseGraphFactor f12 = RelativePoseFactor(1, 2, random_pose(0.3));  // id = a
  PoseGraphFactor f31 = RelativePoseFactor(3, 1, random_pose(0.3));  // id = b (node 3 is older in the factor)
  f12.robust = RobustKernel::Huber(0.5);
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) f31.sqrt_information(r, c) += 0.1 * n(rng);  // a full W
  }
  g.Update(0, x0, {AnchorPrior(0, x0)});
  g.Update(1, x1, {RelativePoseFactor(0, 1, random_pose(0.2))});
  g.Update(2, x2, {f12});
  g.Update(3, x3, {RelativePoseFactor(2, 3, random_pose(0.2)), f31});
  const Rigid3d anchor_from_1 = g.Estimate(0).Between(g.Estimate(1));
  g.Retire(1, 0);
  g.Update(4, random_pose(1.0), {RelativePoseFactor(3, 4, random_pose(0.2))});  // applies it
  ASSERT_EQ(g.num_retired(), 1u);
  EXPECT_EQ(g.estimates().count(1), 0u);
  EXPECT_TRUE(g.Estimate(1).ToMatrix().isApprox((g.Estimate(0) * anchor_from_1).ToMatrix(), 1e-12));
  const PoseGraph kept = g.ToPoseGraph();
  const PoseGraphFactor* g02 = nullptr;
  const PoseGraphFactor* g30 = nullptr;
  for (const PoseGraphFactor& f : kept.factors()) {
    EXPECT_TRUE(f.a != 1 && f.b != 1);
    if (f.a == 0 && f.b == 2) g02 = &f;
    if (f.a == 3 && f.b == 0) g30 = &f;
  }
  ASSERT_NE(g02, nullptr);
  ASSERT_NE(g30, nullptr);
  for (int trial = 0; trial < 20; ++trial) {
    const Rigid3d y0 = random_pose(1.0), y2 = random_pose(1.0), y3 = random_pose(1.0);
    const Rigid3d y1 = y0 * anchor_from_1;
    EXPECT_NEAR(FactorCost(*g02, y0, y2), FactorCost(f12, y1, y2), 1e-9 * (1 + FactorCost(f12, y1, y2)));
    EXPECT_NEAR(FactorCost(*g30, y3, y0), FactorCost(f31, y3, y1), 1e-9 * (1 + FactorCost(f31, y3, y1)));
  }
  EXPECT_THROW(g.Retire(1, 0), Error);  // gone already
  EXPECT_THROW(g.Retire(0, 2), Error);  // the first node stays
}

// A loop edge re-expressed by a retirement carries no new information: it schedules no global
// solve and no loop correction (which would move the newest nodes by its residual again).
TEST(OnlinePoseGraph, RetirementAddsNoLoop) {
  OnlinePoseGraphOptions options;
  options.background = false;
  options.window_size = 1;
  options.loop_gap = 2;
  options.global_every = 0;
  OnlinePoseGraph g(options);
  const Rigid3d step(SO3d(), Eigen::Vector3d(1, 0, 0));
  g.Update(0, Rigid3d(), {AnchorPrior(0, Rigid3d())});
  for (int t = 1; t <= 5; ++t) {
    std::vector<PoseGraphFactor> f = {RelativePoseFactor(t - 1, t, step.Inverse())};
    if (t == 5) f.push_back(RelativePoseFactor(1, 5, Rigid3d(SO3d(), Eigen::Vector3d(-4.2, 0, 0))));  // a loop
    const OnlineUpdateResult r = g.Update(t, Rigid3d(SO3d(), Eigen::Vector3d(t, 0, 0)), f);
    EXPECT_EQ(r.global_scheduled, t == 5) << t;
  }
  g.Retire(1, 0);  // its loop edge (1, 5) becomes (0, 5)
  const OnlineUpdateResult r = g.Update(6, Rigid3d(SO3d(), Eigen::Vector3d(6, 0, 0)),
                                        {RelativePoseFactor(5, 6, step.Inverse())});
  EXPECT_EQ(g.num_retired(), 1u);
  EXPECT_FALSE(r.global_scheduled);
  bool moved = false;
  for (const PoseGraphFactor& f : g.ToPoseGraph().factors()) moved = moved || (f.a == 0 && f.b == 5);
  EXPECT_TRUE(moved);
  EXPECT_THROW(g.Update(7, Rigid3d(), {RelativePoseFactor(1, 7, step)}), Error);  // names a retired node
}

// The stream of RunStream with every non-keyframe (all but every 5th) leaving once 30 nodes old:
// the graph holds the keyframes and the recent nodes, every node keeps an estimate, and the final
// trajectory stays close to the full graph's (the dropped measurements are the approximation).
TEST(OnlinePoseGraph, KeyframeSkeletonStaysBoundedAndAccurate) {
  const int n = 400;
  const Stream s = MakeStream(n, 43);
  double error[2] = {0, 0};
  size_t kept_nodes = 0, kept_factors[2] = {0, 0};
  for (int bounded = 0; bounded < 2; ++bounded) {
    OnlinePoseGraphOptions options;
    options.background = true;
    options.loop_gap = 20;
    options.global_every = 50;
    OnlinePoseGraph online(options);
    for (int t = 0; t < n; ++t) {
      const Rigid3d initial =
          t == 0 ? s.truth[0] : online.Estimate(t - 1) * s.measured_step[static_cast<size_t>(t)].Inverse();
      online.Update(t, initial, s.factors[static_cast<size_t>(t)]);
      const int old = t - 30;
      if (bounded == 1 && old > 0 && old % 5 != 0) online.Retire(old, old - old % 5);
    }
    online.Finalize();
    for (int t = 0; t < n; ++t) {
      error[bounded] += (online.Estimate(t).translation() - s.truth[static_cast<size_t>(t)].translation()).norm() / n;
    }
    kept_factors[bounded] = online.num_factors();
    if (bounded == 1) kept_nodes = online.estimates().size();
  }
  // 80 keyframes + the last 30 nodes (of which 6 keyframes).
  EXPECT_EQ(kept_nodes, 80u + 24u);
  EXPECT_LT(kept_factors[1], kept_factors[0] / 2);
  EXPECT_LT(error[1], 0.5);
  EXPECT_LT(error[1], 2.0 * error[0] + 0.05) << "full graph " << error[0];
  std::printf("mean error: full graph %.4f, skeleton %.4f; factors %zu vs %zu\n", error[0], error[1],
              kept_factors[0], kept_factors[1]);
}

// Save / Load (a run checkpoint): a graph saved mid-stream (with retirements pending and done,
// queued factors, loops) and loaded into a fresh one goes on exactly as the original: with
// synchronous solves bit for bit at every update and after Finalize; with background solves (a
// solve may be running at the save: Save waits for it and its result is applied after Load) as
// accurately (the moments solves land at differ between any two runs, and with them the offsets
// of retired nodes).
TEST(OnlinePoseGraph, SavedAndLoadedGoesOnAsTheOriginal) {
  const int n = 240;
  const Stream s = MakeStream(n, 47);
  for (const bool background : {false, true}) {
    SCOPED_TRACE(background ? "background solves" : "synchronous solves");
    OnlinePoseGraphOptions options;
    options.background = background;
    options.loop_gap = 20;
    options.global_every = 30;
    OnlinePoseGraph full(options);
    auto run = std::make_unique<OnlinePoseGraph>(options);
    const auto step = [&](OnlinePoseGraph& g, int t) {
      const Rigid3d initial =
          t == 0 ? s.truth[0] : g.Estimate(t - 1) * s.measured_step[static_cast<size_t>(t)].Inverse();
      std::vector<PoseGraphFactor> factors = s.factors[static_cast<size_t>(t)];
      // A factor to the next node, queued until it arrives.
      if (t % 17 == 3) factors.push_back(RelativePoseFactor(t, t + 1, s.measured_step[static_cast<size_t>(t + 1)]));
      g.Update(t, initial, factors);
      const int old = t - 25;
      if (old > 0 && old % 5 != 0) g.Retire(old, old - old % 5);  // loops link multiples of 5
    };
    for (int t = 0; t < n; ++t) {
      step(full, t);
      if (t == 77 || t == 160) {
        std::ostringstream os;
        BinaryWriter w(&os);
        run->Save(w);
        run = std::make_unique<OnlinePoseGraph>(options);
        BinaryReader r(os.str(), "graph.bin");
        run->Load(r);
        EXPECT_TRUE(r.at_end());
      }
      step(*run, t);
      if (!background) {
        ASSERT_EQ(run->Estimate(t).ToMatrix(), full.Estimate(t).ToMatrix()) << "update " << t;
        ASSERT_EQ(run->num_factors(), full.num_factors()) << "update " << t;
      }
    }
    full.Finalize();
    run->Finalize();
    EXPECT_EQ(run->estimates().size(), full.estimates().size());
    EXPECT_LT(run->estimates().size(), static_cast<size_t>(n) / 2);
    if (!background) {
      EXPECT_EQ(run->Cost(), full.Cost());
      for (int t = 0; t < n; ++t) {
        ASSERT_EQ(run->Estimate(t).ToMatrix(), full.Estimate(t).ToMatrix()) << "final " << t;
      }
    } else {
      // When a solve lands decides the offsets retired nodes keep (in any two runs): the same
      // accuracy, not the same bits.
      EXPECT_NEAR(run->Cost(), full.Cost(), 0.1 * full.Cost());
      double error = 0.0, full_error = 0.0;
      for (int t = 0; t < n; ++t) {
        error += (run->Estimate(t).translation() - s.truth[static_cast<size_t>(t)].translation()).norm() / n;
        full_error += (full.Estimate(t).translation() - s.truth[static_cast<size_t>(t)].translation()).norm() / n;
      }
      EXPECT_LT(error, 1.2 * full_error + 0.01);
    }
  }
}

TEST(OnlinePoseGraph, LoadRefusesAShortFile) {
  const Stream s = MakeStream(40, 3);
  OnlinePoseGraphOptions options;
  options.background = false;
  OnlinePoseGraph g(options);
  for (int t = 0; t < 40; ++t) g.Update(t, s.truth[static_cast<size_t>(t)], s.factors[static_cast<size_t>(t)]);
  std::ostringstream os;
  BinaryWriter w(&os);
  g.Save(w);
  OnlinePoseGraph other(options);
  BinaryReader r(os.str().substr(0, os.str().size() - 9), "short.bin");
  try {
    other.Load(r);
    ADD_FAILURE() << "a cut file loaded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("short.bin: truncated"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace scal3r
