// The Lie-group test contract (modelled on ceres' manifold_test_utils.h and gtsam's testLie.h),
// applied to SO3d, Rigid3d and Sim3d: identity, Exp/Log round trips, inverse, Between, Adjoint,
// the algebra adjoint, and every analytic Jacobian against central differences in the right
// local coordinates local(y0, y) = Log(y0^-1 y).
#pragma once

#include <cmath>
#include <random>
#include <sstream>
#include <string>

#include <Eigen/Core>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "scal3r/geometry/rigid3.h"
#include "scal3r/geometry/sim3.h"
#include "scal3r/geometry/so3.h"

namespace scal3r {
namespace testing {

// The homogeneous matrix of a group element, for comparisons and readable failure messages.
inline Eigen::Matrix4d HomogeneousMatrix(const SO3d& x) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = x.matrix();
  return m;
}
inline Eigen::Matrix4d HomogeneousMatrix(const Rigid3d& x) { return x.ToMatrix(); }
inline Eigen::Matrix4d HomogeneousMatrix(const Sim3d& x) { return x.ToMatrix(); }

// Matches a group element whose homogeneous matrix is within `tol` (max abs) of `expected`'s.
MATCHER_P2(LieGroupNear, expected, tol, "") {
  const Eigen::Matrix4d a = HomogeneousMatrix(arg);
  const Eigen::Matrix4d b = HomogeneousMatrix(expected);
  const double diff = (a - b).cwiseAbs().maxCoeff();
  if (diff <= tol) return true;
  *result_listener << "max abs difference " << diff << "\nactual:\n" << a << "\nexpected:\n" << b;
  return false;
}

// Matches an Eigen matrix within `tol` (max abs) of `expected`.
MATCHER_P2(EigenNear, expected, tol, "") {
  const double diff = (arg - expected).cwiseAbs().maxCoeff();
  if (diff <= tol) return true;
  *result_listener << "max abs difference " << diff << "\nactual:\n" << arg << "\nexpected:\n"
                   << expected;
  return false;
}

// A random tangent vector with every entry uniform in [-scale, scale].
template <typename G>
typename G::Tangent RandomTangent(std::mt19937& rng, double scale) {
  std::uniform_real_distribution<double> uniform(-scale, scale);
  typename G::Tangent xi;
  for (int i = 0; i < G::kDim; ++i) xi(i) = uniform(rng);
  return xi;
}

template <typename G>
G RandomElement(std::mt19937& rng) {
  return G::Random(rng);
}

template <typename G>
typename G::Tangent Local(const G& y0, const G& y) {
  return y0.Between(y).Log();
}

// Numeric Jacobian of f: G -> G at x in right local coordinates (central differences).
template <typename G, typename F>
typename G::Jacobian NumericJacobian(const F& f, const G& x, double h = 1e-6) {
  const G y0 = f(x);
  typename G::Jacobian J;
  for (int i = 0; i < G::kDim; ++i) {
    typename G::Tangent d = G::Tangent::Zero();
    d(i) = h;
    const G plus = f(x.Compose(G::Exp(d)));
    const G minus = f(x.Compose(G::Exp(-d)));
    J.col(i) = (Local(y0, plus) - Local(y0, minus)) / (2.0 * h);
  }
  return J;
}

// Applies the whole contract to group G with `trials` random elements.
template <typename G>
void ExpectLieGroupContract(uint32_t seed, int trials = 25) {
  using Tangent = typename G::Tangent;
  using Jacobian = typename G::Jacobian;
  constexpr double kTol = 1e-9;
  constexpr double kJacobianTol = 1e-6;
  std::mt19937 rng(seed);

  // Identity.
  EXPECT_THAT(G::Exp(Tangent::Zero()), LieGroupNear(G(), 0.0));
  EXPECT_THAT(G().Log(), EigenNear(Tangent::Zero(), 0.0));

  for (int trial = 0; trial < trials; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    const G a = RandomElement<G>(rng);
    const G b = RandomElement<G>(rng);
    // Tangents mixing ordinary, tiny (Taylor branches) and near-pi angles.
    const double scales[3] = {1.0, 1e-7, 1.8};
    const Tangent xi = RandomTangent<G>(rng, scales[trial % 3]);

    // Round trips.
    EXPECT_THAT(G::Exp(a.Log()), LieGroupNear(a, kTol));
    EXPECT_THAT(G::Exp(xi).Log(), EigenNear(xi, kTol));
    // Inverse and Between.
    EXPECT_THAT(a.Compose(a.Inverse()), LieGroupNear(G(), kTol));
    EXPECT_THAT(a.Inverse().Compose(a), LieGroupNear(G(), kTol));
    EXPECT_THAT(a.Between(b), LieGroupNear(a.Inverse().Compose(b), kTol));
    const Eigen::Matrix4d composed = HomogeneousMatrix(a) * HomogeneousMatrix(b);
    EXPECT_THAT(HomogeneousMatrix(a.Compose(b)), EigenNear(composed, kTol));
    // Adjoint: Exp(Ad(a) xi) = a Exp(xi) a^-1.
    EXPECT_THAT(G::Exp(a.Adjoint() * xi),
                LieGroupNear(a.Compose(G::Exp(xi)).Compose(a.Inverse()), kTol));
    // Algebra adjoint: d/dt Ad(Exp(t u)) w at t = 0 equals ad(u) w.
    {
      const Tangent u = RandomTangent<G>(rng, 1.0);
      const Tangent w = RandomTangent<G>(rng, 1.0);
      const double h = 1e-6;
      const Tangent numeric =
          (G::Exp(h * u).Adjoint() * w - G::Exp(-h * u).Adjoint() * w) / (2.0 * h);
      EXPECT_THAT(Tangent(G::AdjointAlgebra(u) * w), EigenNear(numeric, kJacobianTol));
    }

    // Jacobians.
    Jacobian H, H2;
    {
      G::Exp(xi, &H);
      Jacobian numeric;
      const G y0 = G::Exp(xi);
      for (int i = 0; i < G::kDim; ++i) {
        Tangent d = Tangent::Zero();
        d(i) = 1e-6;
        numeric.col(i) = (Local(y0, G::Exp(xi + d)) - Local(y0, G::Exp(xi - d))) / 2e-6;
      }
      EXPECT_THAT(H, EigenNear(numeric, kJacobianTol)) << "Exp Jacobian";
    }
    {
      a.Log(&H);
      Jacobian numeric;
      for (int i = 0; i < G::kDim; ++i) {
        Tangent d = Tangent::Zero();
        d(i) = 1e-6;
        numeric.col(i) = (a.Compose(G::Exp(d)).Log() - a.Compose(G::Exp(-d)).Log()) / 2e-6;
      }
      EXPECT_THAT(H, EigenNear(numeric, kJacobianTol)) << "Log Jacobian";
    }
    {
      a.Inverse(&H);
      const auto numeric = NumericJacobian<G>([](const G& x) { return x.Inverse(); }, a);
      EXPECT_THAT(H, EigenNear(numeric, kJacobianTol)) << "Inverse Jacobian";
    }
    {
      a.Compose(b, &H, &H2);
      const auto numeric_a = NumericJacobian<G>([&](const G& x) { return x.Compose(b); }, a);
      const auto numeric_b = NumericJacobian<G>([&](const G& x) { return a.Compose(x); }, b);
      EXPECT_THAT(H, EigenNear(numeric_a, kJacobianTol)) << "Compose Jacobian (this)";
      EXPECT_THAT(H2, EigenNear(numeric_b, kJacobianTol)) << "Compose Jacobian (other)";
    }
    {
      a.Between(b, &H, &H2);
      const auto numeric_a = NumericJacobian<G>([&](const G& x) { return x.Between(b); }, a);
      const auto numeric_b = NumericJacobian<G>([&](const G& x) { return a.Between(x); }, b);
      EXPECT_THAT(H, EigenNear(numeric_a, kJacobianTol)) << "Between Jacobian (this)";
      EXPECT_THAT(H2, EigenNear(numeric_b, kJacobianTol)) << "Between Jacobian (other)";
    }
  }
}

}  // namespace testing
}  // namespace scal3r
