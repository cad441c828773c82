#include "scal3r/backend/pose_graph.h"

#include <random>

#include <gtest/gtest.h>

#include "scal3r/backend/g2o_graph.h"
#include "scal3r/geometry/lie_group_test_utils.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

using testing::EigenNear;

PoseGraphFactor RandomBetween(std::mt19937& rng, ResidualType residual) {
  PoseGraphFactor f;
  f.a = 0;
  f.b = 1;
  f.measured = Rigid3d::Random(rng, 1.0);
  f.residual = residual;
  return f;
}

void ExpectJacobiansMatchNumeric(const PoseGraphFactor& f, const Rigid3d& xa, const Rigid3d& xb) {
  Vector6d e;
  Matrix6d Ja, Jb;
  EvaluateFactorError(f, xa, xb, &e, &Ja, &Jb);
  Matrix6d Na, Nb;
  const double h = 1e-6;
  for (int i = 0; i < 6; ++i) {
    Vector6d d = Vector6d::Zero();
    d(i) = h;
    Vector6d ep, em;
    EvaluateFactorError(f, xa.Compose(Rigid3d::Exp(d)), xb, &ep, nullptr, nullptr);
    EvaluateFactorError(f, xa.Compose(Rigid3d::Exp(-d)), xb, &em, nullptr, nullptr);
    Na.col(i) = (ep - em) / (2 * h);
    EvaluateFactorError(f, xa, xb.Compose(Rigid3d::Exp(d)), &ep, nullptr, nullptr);
    EvaluateFactorError(f, xa, xb.Compose(Rigid3d::Exp(-d)), &em, nullptr, nullptr);
    Nb.col(i) = (ep - em) / (2 * h);
  }
  EXPECT_THAT(Ja, EigenNear(Na, 1e-6));
  if (f.kind == PoseGraphFactor::Kind::kBetween) {
    EXPECT_THAT(Jb, EigenNear(Nb, 1e-6));
  }
}

TEST(PoseGraphFactor, JacobiansMatchCentralDifferences) {
  std::mt19937 rng(17);
  for (int trial = 0; trial < 20; ++trial) {
    const Rigid3d xa = Rigid3d::Random(rng), xb = Rigid3d::Random(rng);
    ExpectJacobiansMatchNumeric(RandomBetween(rng, ResidualType::kLog), xa, xb);
    ExpectJacobiansMatchNumeric(RandomBetween(rng, ResidualType::kQuaternion), xa, xb);
    PoseGraphFactor prior;
    prior.kind = PoseGraphFactor::Kind::kPrior;
    prior.measured = Rigid3d::Random(rng);
    ExpectJacobiansMatchNumeric(prior, xa, xa);
  }
}

TEST(PoseGraphFactor, ErrorIsZeroForConsistentMeasurements) {
  std::mt19937 rng(18);
  const Rigid3d xa = Rigid3d::Random(rng), xb = Rigid3d::Random(rng);
  for (ResidualType residual : {ResidualType::kLog, ResidualType::kQuaternion}) {
    PoseGraphFactor f;
    f.measured = xa.Between(xb);
    f.residual = residual;
    Vector6d e;
    EvaluateFactorError(f, xa, xb, &e, nullptr, nullptr);
    EXPECT_LT(e.norm(), 1e-12);
  }
}

TEST(PoseGraphFactor, LogResidualIsRotationFirst) {
  PoseGraphFactor f;  // identity measurement
  const Rigid3d xa;
  const Rigid3d xb(SO3d::Exp(Eigen::Vector3d(0.1, 0, 0)), Eigen::Vector3d(0, 0, 0));
  Vector6d e;
  EvaluateFactorError(f, xa, xb, &e, nullptr, nullptr);
  EXPECT_NEAR(e(0), 0.1, 1e-12);
  EXPECT_NEAR(e.tail<3>().norm(), 0.0, 1e-12);
}

TEST(RobustKernel, HuberMatchesGtsam) {
  const RobustKernel huber = RobustKernel::Huber(1.345);
  EXPECT_DOUBLE_EQ(huber.Loss(1.0), 0.5);
  EXPECT_DOUBLE_EQ(huber.Weight(1.0), 1.0);
  EXPECT_DOUBLE_EQ(huber.Loss(3.0), 1.345 * 3.0 - 0.5 * 1.345 * 1.345);
  EXPECT_DOUBLE_EQ(huber.Weight(3.0), 1.345 / 3.0);
  EXPECT_DOUBLE_EQ(RobustKernel::None().Loss(3.0), 4.5);
  // One weight for the whole whitened vector: two half-size components count like their norm.
  PoseGraphFactor f;
  f.robust = huber;
  const Rigid3d xb(SO3d(), Eigen::Vector3d(3.0, 4.0, 0.0));  // |e| = 5
  EXPECT_DOUBLE_EQ(FactorCost(f, Rigid3d(), xb), 1.345 * 5.0 - 0.5 * 1.345 * 1.345);
}

TEST(G2oPoseGraph, QuaternionCostIsHalfMahalanobis) {
  std::mt19937 rng(19);
  G2oGraph g2o;
  g2o.vertices = {{0, Rigid3d::Random(rng)}, {1, Rigid3d::Random(rng)}};
  G2oEdge edge;
  edge.a = 0;
  edge.b = 1;
  edge.a_from_b = Rigid3d::Random(rng);
  Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Random();
  edge.information = A * A.transpose() + Matrix6d::Identity();
  g2o.edges = {edge};
  const PoseGraph graph = PoseGraphFromG2o(g2o, G2oPoseGraphOptions());
  Vector6d e;
  EvaluateFactorError(graph.factors()[0], graph.node(0), graph.node(1), &e, nullptr, nullptr);
  EXPECT_NEAR(graph.Cost(), 0.5 * e.dot(edge.information * e), 1e-9 * graph.Cost());
  // A non-positive-definite information matrix is rejected, naming the line.
  g2o.edges[0].information(0, 0) = -1.0;
  g2o.edges[0].line = 42;
  try {
    PoseGraphFromG2o(g2o, G2oPoseGraphOptions());
    FAIL();
  } catch (const Error& err) {
    EXPECT_NE(std::string(err.what()).find("42"), std::string::npos) << err.what();
  }
}

}  // namespace
}  // namespace scal3r
