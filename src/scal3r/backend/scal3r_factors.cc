#include "scal3r/backend/scal3r_factors.h"

#include <cmath>
#include <cstdlib>

#include "scal3r/geometry/rotation.h"

namespace scal3r {
namespace {

PoseGraphFactor Between(node_t a, node_t b, const Rigid3d& a_from_b, double sigma_rot,
                        double sigma_trans, double huber_k) {
  PoseGraphFactor f;
  f.kind = PoseGraphFactor::Kind::kBetween;
  f.a = a;
  f.b = b;
  f.measured = a_from_b;
  Vector6d sigmas;
  sigmas << sigma_rot, sigma_rot, sigma_rot, sigma_trans, sigma_trans, sigma_trans;
  f.sqrt_information = PoseGraphFactor::SqrtInformationFromSigmas(sigmas);
  f.residual = ResidualType::kLog;
  f.robust = RobustKernel::Huber(huber_k);
  return f;
}

PoseGraphFactor Prior(node_t id, const Rigid3d& value, double sigma_rot, double sigma_trans) {
  PoseGraphFactor f;
  f.kind = PoseGraphFactor::Kind::kPrior;
  f.a = f.b = id;
  f.measured = value;
  Vector6d sigmas;
  sigmas << sigma_rot, sigma_rot, sigma_rot, sigma_trans, sigma_trans, sigma_trans;
  f.sqrt_information = PoseGraphFactor::SqrtInformationFromSigmas(sigmas);
  return f;
}

}  // namespace

PoseGraphFactor RelativePoseFactor(node_t ref, node_t cur, const Rigid3d& cur_from_ref,
                                   double sigma_scale, const RelativePoseNoise& noise) {
  const double gap = std::max<double>(1.0, static_cast<double>(std::llabs(cur - ref)));
  const double s = std::pow(gap, noise.gap_power) * sigma_scale;
  return Between(ref, cur, cur_from_ref.Inverse(), noise.sigma_rot_base * s,
                 noise.sigma_trans_base * s, noise.huber_k);
}

PoseGraphFactor IdentityFactor(node_t previous, node_t cur, const RelativePoseNoise& noise) {
  return Between(previous, cur, Rigid3d(), noise.sigma_rot_base * 0.001,
                 noise.sigma_trans_base * 0.001, noise.huber_k);
}

std::optional<PoseGraphFactor> LoopFactor(node_t ref, node_t cur, const Rigid3d& cur_from_ref,
                                          double max_angle_deg, double max_translation,
                                          const RelativePoseNoise& noise) {
  const double angle_deg = RadToDeg(cur_from_ref.rotation().Log().norm());
  if (angle_deg > max_angle_deg || cur_from_ref.translation().norm() > max_translation) {
    return std::nullopt;
  }
  return Between(ref, cur, cur_from_ref.Inverse(), noise.sigma_rot_base, noise.sigma_trans_base,
                 noise.huber_k);
}

PoseGraphFactor WeakPrior(node_t id, const Rigid3d& world_from_cam) {
  return Prior(id, world_from_cam, 0.5, 2.0);
}

PoseGraphFactor PosePrior(node_t id, const Rigid3d& world_from_cam, double sigma_rot, double sigma_trans) {
  return Prior(id, world_from_cam, sigma_rot, sigma_trans);
}

PoseGraphFactor AnchorPrior(node_t id, const Rigid3d& world_from_cam) {
  return Prior(id, world_from_cam, 1e-6, 1e-6);
}

}  // namespace scal3r
