// CUT3R's training objective: the sanity properties of cut3r-training.md section 8 (a perfect
// prediction costs ~0, scale invariance for non-metric samples only, the confidence's optimum) and
// autograd against finite differences on a tiny float64 batch.
#include <cmath>

#include <gtest/gtest.h>

#include "scal3r/train/cut3r_loss.h"

namespace scal3r {
namespace train {
namespace {

constexpr int64_t B = 2, H = 3, W = 4, N = 3;

torch::Tensor RandomPose(int64_t b, double scale) {
  torch::Tensor T = torch::eye(4, torch::kFloat64).repeat({b, 1, 1});
  for (int64_t k = 0; k < b; ++k) {
    const auto w = torch::randn({3}, torch::kFloat64) * 0.3;
    const double angle = w.norm().item<double>();
    const auto axis = w / angle;
    const auto K = torch::zeros({3, 3}, torch::kFloat64);
    K[0][1] = -axis[2];
    K[0][2] = axis[1];
    K[1][0] = axis[2];
    K[1][2] = -axis[0];
    K[2][0] = -axis[1];
    K[2][1] = axis[0];
    const auto R = torch::eye(3, torch::kFloat64) + std::sin(angle) * K + (1 - std::cos(angle)) * K.matmul(K);
    T[k].slice(0, 0, 3).slice(1, 0, 3).copy_(R);
    T[k].slice(0, 0, 3).select(1, 3).copy_(torch::randn({3}, torch::kFloat64) * scale);
  }
  return T;
}

torch::Tensor ApplyInverse(const torch::Tensor& T, const torch::Tensor& pts) {
  const auto inv = torch::inverse(T);
  return torch::einsum("bij,bhwj->bhwi", {inv.slice(1, 0, 3).slice(2, 0, 3), pts}) +
         inv.slice(1, 0, 3).select(2, 3).unsqueeze(1).unsqueeze(1);
}

struct Batch {
  std::vector<BackboneTarget> targets;
  std::vector<BackbonePrediction> perfect;
};

// Views of a random scene; `sky` marks a few pixels as sky (depth < 0, not valid).
Batch MakeBatch(bool sky) {
  torch::manual_seed(3);
  Batch batch;
  for (int64_t i = 0; i < N; ++i) {
    BackboneTarget t;
    t.camera_pose = RandomPose(B, 1.0);
    t.pts3d = torch::randn({B, H, W, 3}, torch::kFloat64) * 2.0 + 3.0;
    t.valid = torch::ones({B, H, W}, torch::kBool);
    t.sky = torch::zeros({B, H, W}, torch::kBool);
    if (sky) {
      t.valid[0][0][0] = false;
      t.sky[0][0][0] = true;
      t.pts3d[0][0][0] = std::nan("");  // never read
    }
    t.img = torch::rand({B, 3, H, W}, torch::kFloat64) * 2 - 1;
    batch.targets.push_back(t);
  }
  const auto ref_from_world = torch::inverse(batch.targets[0].camera_pose);
  for (int64_t i = 0; i < N; ++i) {
    const BackboneTarget& t = batch.targets[static_cast<size_t>(i)];
    BackbonePrediction p;
    const auto world = torch::where(t.valid.unsqueeze(-1), t.pts3d, torch::zeros_like(t.pts3d));
    p.pts3d_self = ApplyInverse(t.camera_pose, world);
    p.pts3d_other = ApplyInverse(batch.targets[0].camera_pose, world);
    p.conf_self = torch::full({B, H, W}, 1.0 + 1e-9, torch::kFloat64);
    p.conf_other = p.conf_self.clone();
    p.camera_pose = PoseEncoding(torch::matmul(ref_from_world, t.camera_pose));
    p.rgb = t.img.permute({0, 2, 3, 1}).contiguous();
    batch.perfect.push_back(p);
  }
  return batch;
}

TEST(Cut3rLoss, PerfectPredictionCostsNothingButTheSky) {
  const torch::Tensor metric = torch::zeros({B}, torch::kBool);
  Batch clean = MakeBatch(false);
  const Cut3rLoss l = Cut3rTrainingLoss(clean.targets, clean.perfect, metric);
  EXPECT_NEAR(l.total.item<double>(), 0.0, 1e-8);
  EXPECT_NEAR(l.pose.item<double>(), 0.0, 1e-12);
  EXPECT_NEAR(l.rgb.item<double>(), 0.0, 1e-15);
  EXPECT_EQ(l.terms.size(), 2u * N);
  // View 0's cross target is its self target and its pose target the identity.
  EXPECT_TRUE(torch::allclose(clean.perfect[0].pts3d_self, clean.perfect[0].pts3d_other));
  // One sky pixel in each view of sample 0: its term is 2 (the constant) over the view's pixels.
  Batch sky = MakeBatch(true);
  const Cut3rLoss ls = Cut3rTrainingLoss(sky.targets, sky.perfect, metric);
  for (const auto& term : ls.terms) EXPECT_NEAR(term.item<double>(), 2.0 / (B * H * W), 1e-8);
  // (1/N) sum_i (C^self_i + C^cross_i) = 2 x (2 / pixels).
  EXPECT_NEAR(ls.conf_points.item<double>(), 2.0 * 2.0 / (B * H * W), 1e-7);
}

TEST(Cut3rLoss, ScaleInvariantForNonMetricSamplesOnly) {
  Batch batch = MakeBatch(true);
  // A noisy prediction with confidences.
  torch::manual_seed(9);
  for (auto& p : batch.perfect) {
    p.pts3d_self = p.pts3d_self + 0.3 * torch::randn_like(p.pts3d_self);
    p.pts3d_other = p.pts3d_other + 0.3 * torch::randn_like(p.pts3d_other);
    p.conf_self = 1 + torch::rand_like(p.conf_self) * 3;
    p.conf_other = 1 + torch::rand_like(p.conf_other) * 3;
    p.camera_pose = p.camera_pose + 0.1 * torch::randn_like(p.camera_pose);
  }
  auto scaled = batch.perfect;
  for (auto& p : scaled) {
    p.pts3d_self = p.pts3d_self * 3.7;
    p.pts3d_other = p.pts3d_other * 3.7;
    p.camera_pose = p.camera_pose.clone();
    p.camera_pose.slice(1, 0, 3).mul_(3.7);
  }
  const torch::Tensor non_metric = torch::zeros({B}, torch::kBool), metric = torch::ones({B}, torch::kBool);
  const double a = Cut3rTrainingLoss(batch.targets, batch.perfect, non_metric).total.item<double>();
  const double b = Cut3rTrainingLoss(batch.targets, scaled, non_metric).total.item<double>();
  EXPECT_NEAR(a, b, 1e-10 * std::abs(a));
  const double c = Cut3rTrainingLoss(batch.targets, batch.perfect, metric).total.item<double>();
  const double d = Cut3rTrainingLoss(batch.targets, scaled, metric).total.item<double>();
  EXPECT_GT(std::abs(c - d), 0.1 * std::abs(c));
  // Metric samples keep the GT scale for the prediction.
  const Cut3rLoss m = Cut3rTrainingLoss(batch.targets, scaled, metric);
  EXPECT_TRUE(torch::allclose(m.gt_scale, m.pred_scale));
}

TEST(Cut3rLoss, ConfidenceOptimumAndGradients) {
  Batch batch = MakeBatch(false);
  torch::manual_seed(5);
  // Pixel errors: small (0.05 of the scale) in view 1's self map, large elsewhere.
  for (size_t i = 0; i < batch.perfect.size(); ++i) {
    auto& p = batch.perfect[i];
    const double noise = i == 1 ? 0.0 : 2.0;
    p.pts3d_other = p.pts3d_other + noise * torch::randn_like(p.pts3d_other);
    p.pts3d_self = p.pts3d_self + noise * torch::randn_like(p.pts3d_self);
  }
  const torch::Tensor metric = torch::ones({B}, torch::kBool);  // the prediction scale is the GT scale
  auto& p1 = batch.perfect[1];
  const double scale = Cut3rTrainingLoss(batch.targets, batch.perfect, metric).gt_scale[0].item<double>();
  p1.pts3d_self = p1.pts3d_self + 0.05 * scale / std::sqrt(3.0) * torch::ones_like(p1.pts3d_self);  // l = 0.05
  const double base = Cut3rTrainingLoss(batch.targets, batch.perfect, metric).total.item<double>();
  // Where l < alpha a higher confidence lowers the loss (optimum c* = alpha / l = 4).
  auto up = batch.perfect;
  up[1].conf_self = torch::full_like(up[1].conf_self, 4.0);
  EXPECT_LT(Cut3rTrainingLoss(batch.targets, up, metric).total.item<double>(), base);
  auto over = batch.perfect;
  over[1].conf_self = torch::full_like(over[1].conf_self, 40.0);
  EXPECT_GT(Cut3rTrainingLoss(batch.targets, over, metric).total.item<double>(),
            Cut3rTrainingLoss(batch.targets, up, metric).total.item<double>());
  // Where l > alpha the gradient pushes c down towards 1: dC/dc = (l - alpha / c) / count > 0.
  auto probe = batch.perfect;
  for (auto& q : probe) {
    q.conf_self = q.conf_self.clone().set_requires_grad(true);
    q.conf_other = q.conf_other.clone().set_requires_grad(true);
  }
  Cut3rTrainingLoss(batch.targets, probe, metric).total.backward();
  // (Large noise: nearly every pixel of view 0's cross map has l > alpha.)
  EXPECT_GT((probe[0].conf_other.grad() > 0).to(torch::kFloat64).mean().item<double>(), 0.9);
  EXPECT_LT(probe[1].conf_self.grad().max().item<double>(), 0.0);  // l = 0.05 < alpha at c = 1
  // The analytic value: (2 / 2N) (l - alpha / c) / (pixels of the term).
  const double expected = 2.0 / (2 * N) * (0.05 - 0.2 / (1.0 + 1e-9)) / (B * H * W);
  EXPECT_NEAR(probe[1].conf_self.grad()[0][1][2].item<double>(), expected, 1e-9);
}

TEST(Cut3rLoss, GradientsMatchFiniteDifferences) {
  Batch batch = MakeBatch(true);
  torch::manual_seed(11);
  for (auto& p : batch.perfect) {
    p.pts3d_self = p.pts3d_self + 0.5 * torch::randn_like(p.pts3d_self);
    p.pts3d_other = p.pts3d_other + 0.5 * torch::randn_like(p.pts3d_other);
    p.conf_self = 1 + torch::rand_like(p.conf_self) * 2;
    p.conf_other = 1 + torch::rand_like(p.conf_other) * 2;
    p.camera_pose = p.camera_pose + 0.2 * torch::randn_like(p.camera_pose);
    p.rgb = p.rgb + 0.1 * torch::randn_like(p.rgb);
  }
  const torch::Tensor non_metric = torch::zeros({B}, torch::kBool);
  // The points, pose and rgb of view 2 (the confidences enter the scale weights detached, so a
  // finite difference in them is not what autograd computes: checked analytically above).
  auto leaves = batch.perfect;
  for (auto& q : leaves) {
    q.pts3d_self = q.pts3d_self.clone().set_requires_grad(true);
    q.pts3d_other = q.pts3d_other.clone().set_requires_grad(true);
    q.camera_pose = q.camera_pose.clone().set_requires_grad(true);
    q.rgb = q.rgb.clone().set_requires_grad(true);
  }
  Cut3rTrainingLoss(batch.targets, leaves, non_metric).total.backward();
  auto check = [&](torch::Tensor BackbonePrediction::*member, size_t view) {
    const torch::Tensor grad = (leaves[view].*member).grad().contiguous();
    ASSERT_TRUE(grad.defined());
    const torch::Tensor base = batch.perfect[view].*member;
    const double eps = 1e-6;
    double worst = 0, largest = 0;
    for (int64_t k = 0; k < base.numel(); ++k) {
      auto plus = batch.perfect, minus = batch.perfect;
      (plus[view].*member) = base.contiguous().clone();
      (minus[view].*member) = base.contiguous().clone();
      (plus[view].*member).view(-1)[k] += eps;
      (minus[view].*member).view(-1)[k] -= eps;
      const double fd = (Cut3rTrainingLoss(batch.targets, plus, non_metric).total.item<double>() -
                         Cut3rTrainingLoss(batch.targets, minus, non_metric).total.item<double>()) / (2 * eps);
      worst = std::max(worst, std::abs(fd - grad.view(-1)[k].item<double>()));
      largest = std::max(largest, std::abs(fd));
    }
    EXPECT_GT(largest, 0.0);
    EXPECT_LT(worst, 1e-6 * std::max(1.0, largest));
  };
  for (size_t view : {0u, 2u}) {
    check(&BackbonePrediction::pts3d_self, view);
    check(&BackbonePrediction::pts3d_other, view);
    check(&BackbonePrediction::camera_pose, view);
    check(&BackbonePrediction::rgb, view);
  }
  // Sky pixels get no gradient to the points.
  EXPECT_EQ(leaves[0].pts3d_self.grad()[0][0][0].abs().sum().item<double>(), 0.0);
}

}  // namespace
}  // namespace train
}  // namespace scal3r
