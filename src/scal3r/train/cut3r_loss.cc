#include "scal3r/train/cut3r_loss.h"

#include <Eigen/Geometry>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace train {
namespace {

// Applies a [B, 4, 4] transform to [B, H, W, 3] points.
torch::Tensor Transform(const torch::Tensor& T, const torch::Tensor& pts) {
  const auto R = T.slice(1, 0, 3).slice(2, 0, 3);          // [B, 3, 3]
  const auto t = T.slice(1, 0, 3).select(2, 3);            // [B, 3]
  return torch::einsum("bij,bhwj->bhwi", {R, pts}) + t.unsqueeze(1).unsqueeze(1);
}

// sum_p V (w_s |X_s| + w_c |X_c|) over all views, and sum_p V (w_s + w_c): [B] each.
std::pair<torch::Tensor, torch::Tensor> WeightedNormSums(const std::vector<torch::Tensor>& self,
                                                         const std::vector<torch::Tensor>& cross,
                                                         const std::vector<torch::Tensor>& valid,
                                                         const std::vector<torch::Tensor>& w_self,
                                                         const std::vector<torch::Tensor>& w_cross) {
  torch::Tensor num, den;
  for (size_t i = 0; i < self.size(); ++i) {
    const auto v = valid[i].to(self[i].scalar_type());
    const auto n = (v * (w_self[i] * self[i].norm(2, -1) + w_cross[i] * cross[i].norm(2, -1))).sum({1, 2});
    const auto d = (v * (w_self[i] + w_cross[i])).sum({1, 2});
    num = num.defined() ? num + n : n;
    den = den.defined() ? den + d : d;
  }
  return {num, den};
}

}  // namespace

bool Cut3rLossOptions::Check() const {
  SCAL3R_CHECK_OPTION_GT(alpha, 0.0);
  SCAL3R_CHECK_OPTION_GE(sky_loss_value, 0.0);
  return true;
}

torch::Tensor PoseEncoding(const torch::Tensor& pose) {
  const torch::Tensor p = pose.detach().to(torch::kCPU, torch::kFloat64).contiguous();
  const int64_t B = p.size(0);
  torch::Tensor out = torch::empty({B, 7}, torch::kFloat64);
  const double* P = p.data_ptr<double>();
  double* O = out.data_ptr<double>();
  for (int64_t b = 0; b < B; ++b) {
    Eigen::Matrix4d T;
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) T(r, c) = P[b * 16 + r * 4 + c];
    }
    Eigen::Quaterniond q(Eigen::Matrix3d(T.topLeftCorner<3, 3>()));
    q.normalize();
    if (q.w() < 0) q.coeffs() = -q.coeffs();
    const double v[7] = {T(0, 3), T(1, 3), T(2, 3), q.w(), q.x(), q.y(), q.z()};
    for (int k = 0; k < 7; ++k) O[b * 7 + k] = v[k];
  }
  return out.to(pose.device(), pose.scalar_type());
}

Cut3rLoss Cut3rTrainingLoss(const std::vector<BackboneTarget>& targets, const std::vector<BackbonePrediction>& preds,
                            const torch::Tensor& is_metric, const Cut3rLossOptions& o) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid Cut3rLossOptions";
  const size_t N = targets.size();
  SCAL3R_THROW_CHECK(N > 0 && preds.size() == N) << "Cut3rTrainingLoss: " << N << " targets for " << preds.size() << " predictions";
  const torch::Tensor ref_from_world = torch::inverse(targets[0].camera_pose);
  std::vector<torch::Tensor> Xs(N), Xc(N), V(N), S(N), ws(N), wc(N), Xs_hat(N), Xc_hat(N);
  for (size_t i = 0; i < N; ++i) {
    const BackboneTarget& t = targets[i];
    const BackbonePrediction& p = preds[i];
    SCAL3R_THROW_CHECK(p.pts3d_self.sizes() == t.pts3d.sizes() && p.pts3d_other.sizes() == t.pts3d.sizes())
        << "Cut3rTrainingLoss: view " << i << ": predicted and GT point maps differ in shape";
    V[i] = t.valid.to(torch::kBool);
    S[i] = t.sky.defined() ? torch::logical_and(t.sky.to(torch::kBool), torch::logical_not(V[i])) : torch::zeros_like(V[i]);
    // GT points zeroed where invalid (so that no NaN reaches a product), self and cross frames.
    const auto world = torch::where(V[i].unsqueeze(-1), t.pts3d, torch::zeros_like(t.pts3d));
    Xs[i] = Transform(torch::inverse(t.camera_pose), world);
    Xc[i] = Transform(ref_from_world, world);
    ws[i] = p.conf_self.detach().log().clamp_min(1e-3);
    wc[i] = p.conf_other.detach().log().clamp_min(1e-3);
    Xs_hat[i] = p.pts3d_self;
    Xc_hat[i] = p.pts3d_other;
  }
  // Scales (section 2.1).
  const auto [gt_num, gt_den] = WeightedNormSums(Xs, Xc, V, ws, wc);
  const torch::Tensor s = (gt_num / (gt_den + 1e-8)).clamp_min(1e-8).clamp_min(1e-3);
  const auto [pr_num, pr_den] = WeightedNormSums(Xs_hat, Xc_hat, V, ws, wc);
  const torch::Tensor s_pred_raw = (pr_num / (pr_den + 1e-8)).clamp_min(1e-8).clamp_min(1e-3);
  const torch::Tensor metric = is_metric.to(torch::kBool).to(s.device());
  const torch::Tensor s_hat = torch::where(metric, s, s_pred_raw);
  auto bcast = [](const torch::Tensor& x) { return x.view({-1, 1, 1, 1}); };

  // Confidence-weighted L21 per view and term (sections 3.1-3.2).
  Cut3rLoss out;
  for (int cross = 0; cross < 2; ++cross) {
    for (size_t i = 0; i < N; ++i) {
      const auto& x = cross ? Xc[i] : Xs[i];
      const auto& x_hat = cross ? Xc_hat[i] : Xs_hat[i];
      const auto& c = cross ? preds[i].conf_other : preds[i].conf_self;
      const torch::Tensor l = (x_hat / bcast(s_hat) - x / bcast(s)).index({V[i]}).norm(2, -1);
      const torch::Tensor c_valid = c.index({V[i]}), c_sky = c.index({S[i]});
      const int64_t count = l.numel() + c_sky.numel();
      torch::Tensor term = torch::zeros({}, c.options());
      if (count > 0) {
        term = ((c_valid * l - o.alpha * c_valid.log()).sum() +
                (c_sky * o.sky_loss_value - o.alpha * c_sky.log()).sum()) / static_cast<double>(count);
      }
      out.terms.push_back(term);
    }
  }
  torch::Tensor sum = out.terms[0];
  for (size_t k = 1; k < out.terms.size(); ++k) sum = sum + out.terms[k];
  out.conf_points = sum / static_cast<double>(out.terms.size()) * 2.0;

  // Pose (section 3.3): targets ref_from_cam, translation by the point scale.
  const torch::Tensor mask = torch::logical_and(s > 1e-3, s_hat > 1e-3);  // [B]
  std::vector<torch::Tensor> t_errs, q_errs;  // [B] per view
  for (size_t i = 0; i < N; ++i) {
    const torch::Tensor target = PoseEncoding(torch::matmul(ref_from_world, targets[i].camera_pose));
    const torch::Tensor& pred = preds[i].camera_pose;
    t_errs.push_back((pred.slice(1, 0, 3) / s_hat.unsqueeze(1) - target.slice(1, 0, 3) / s.unsqueeze(1)).norm(2, -1));
    q_errs.push_back((pred.slice(1, 3, 7) - target.slice(1, 3, 7)).norm(2, -1));
  }
  const torch::Tensor t_err = torch::stack(t_errs, 1), q_err = torch::stack(q_errs, 1);  // [B, N]
  if (mask.any().item<bool>()) {
    out.pose = t_err.index({mask}).mean() + q_err.index({mask}).mean();
  } else {
    out.pose = torch::zeros({}, preds[0].camera_pose.options());
  }
  // RGB (section 3.4); 0 for a model without an RGB head.
  torch::Tensor rgb;
  for (size_t i = 0; i < N; ++i) {
    if (!preds[i].rgb.defined()) continue;
    const auto e = (preds[i].rgb - targets[i].img.permute({0, 2, 3, 1})).pow(2).mean();
    rgb = rgb.defined() ? rgb + e : e;
  }
  out.rgb = rgb.defined() ? rgb / static_cast<double>(N) : torch::zeros({}, preds[0].pts3d_self.options());
  out.total = out.conf_points + out.pose + out.rgb;
  out.gt_scale = s;
  out.pred_scale = s_hat;
  return out;
}

}  // namespace train
}  // namespace scal3r
