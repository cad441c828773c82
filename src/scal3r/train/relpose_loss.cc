#include "scal3r/train/relpose_loss.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <Eigen/Core>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace train {
namespace {

using torch::indexing::Slice;

// pts [B, H, W, 3] mapped by T [B, 4, 4].
torch::Tensor Transform(const torch::Tensor& T, const torch::Tensor& pts) {
  const torch::Tensor R = T.narrow(1, 0, 3).narrow(2, 0, 3);  // [B, 3, 3]
  const torch::Tensor t = T.narrow(1, 0, 3).select(2, 3);     // [B, 3]
  const int64_t B = pts.size(0);
  const torch::Tensor flat = pts.reshape({B, -1, 3});
  return (torch::matmul(flat, R.transpose(1, 2)) + t.unsqueeze(1)).reshape(pts.sizes());
}

// pytorch3d's matrix_to_quaternion (w, x, y, z), made w >= 0 and unit, then back to a matrix
// (the GT rotations' round trip), in float32 like the reference.
Eigen::Matrix3f QuaternionRoundTrip(const Eigen::Matrix3f& m) {
  const float q_in[4] = {1.f + m(0, 0) + m(1, 1) + m(2, 2), 1.f + m(0, 0) - m(1, 1) - m(2, 2),
                         1.f - m(0, 0) + m(1, 1) - m(2, 2), 1.f - m(0, 0) - m(1, 1) + m(2, 2)};
  float q_abs[4];
  for (int k = 0; k < 4; ++k) q_abs[k] = q_in[k] > 0.f ? std::sqrt(q_in[k]) : 0.f;
  const float cand[4][4] = {
      {q_abs[0] * q_abs[0], m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)},
      {m(2, 1) - m(1, 2), q_abs[1] * q_abs[1], m(1, 0) + m(0, 1), m(0, 2) + m(2, 0)},
      {m(0, 2) - m(2, 0), m(1, 0) + m(0, 1), q_abs[2] * q_abs[2], m(1, 2) + m(2, 1)},
      {m(1, 0) - m(0, 1), m(2, 0) + m(0, 2), m(2, 1) + m(1, 2), q_abs[3] * q_abs[3]}};
  int best = 0;
  for (int k = 1; k < 4; ++k) {
    if (q_abs[k] > q_abs[best]) best = k;
  }
  float q[4];
  const float denom = 2.f * std::max(q_abs[best], 0.1f);
  for (int k = 0; k < 4; ++k) q[k] = cand[best][k] / denom;
  if (q[0] < 0.f) {
    for (float& v : q) v = -v;
  }
  const float n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (float& v : q) v /= n;
  const float r = q[0], i = q[1], j = q[2], k = q[3];
  const float s = 2.f / (r * r + i * i + j * j + k * k);
  Eigen::Matrix3f R;
  R << 1 - s * (j * j + k * k), s * (i * j - k * r), s * (i * k + j * r),
      s * (i * j + k * r), 1 - s * (i * i + k * k), s * (j * k - i * r),
      s * (i * k - j * r), s * (j * k + i * r), 1 - s * (i * i + j * j);
  return R;
}

Eigen::Matrix4f ToEigen(const torch::Tensor& T) {  // [4, 4] float32 CPU
  const torch::Tensor c = T.to(torch::kFloat32).cpu().contiguous();
  Eigen::Matrix4f m;
  for (int r = 0; r < 4; ++r) {
    for (int k = 0; k < 4; ++k) m(r, k) = c[r][k].item<float>();
  }
  return m;
}

}  // namespace

bool RelativePoseLossOptions::Check() const {
  SCAL3R_CHECK_OPTION_GT(align_points, 0);
  SCAL3R_CHECK_OPTION_GE(trans_weight, 0.0);
  SCAL3R_CHECK_OPTION_GE(rot_weight, 0.0);
  return true;
}

double WeightedL1Scale(const torch::Tensor& x_in, const torch::Tensor& y_in, const torch::Tensor& w_in) {
  const torch::Tensor x0 = x_in.to(torch::kFloat32).cpu().contiguous(), y0 = y_in.to(torch::kFloat32).cpu().contiguous();
  const torch::Tensor w0 = w_in.to(torch::kFloat32).cpu().contiguous();
  const int64_t n = x0.numel();
  const float *X = x0.data_ptr<float>(), *Y = y0.data_ptr<float>(), *W = w0.data_ptr<float>();
  std::vector<float> r(static_cast<size_t>(n)), wx(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    const float s = X[i] > 0.f ? 1.f : (X[i] < 0.f ? -1.f : 0.f);
    const float x = s * X[i], y = s * Y[i];
    r[static_cast<size_t>(i)] = y / std::max(x, 1e-7f);
    wx[static_cast<size_t>(i)] = W[i] * x;
  }
  std::vector<int64_t> order(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) order[static_cast<size_t>(i)] = i;
  std::stable_sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return r[static_cast<size_t>(a)] < r[static_cast<size_t>(b)]; });
  float total = 0.f;
  for (const float v : wx) total += v;
  float cumsum = 0.f;
  for (const int64_t i : order) {
    cumsum += wx[static_cast<size_t>(i)];
    if (2.f * cumsum - total >= 0.f) return r[static_cast<size_t>(i)];
  }
  return n > 0 ? r[static_cast<size_t>(order.back())] : 0.0;
}

RelativePoseLoss ComputeRelativePoseLoss(const std::vector<ViewTarget>& targets,
                                         const std::vector<ViewPrediction>& predictions,
                                         const RelativePoseLossOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid RelativePoseLossOptions";
  SCAL3R_THROW_CHECK(!targets.empty() && targets.size() == predictions.size())
      << "relative-pose loss: " << targets.size() << " targets for " << predictions.size() << " predictions";
  const size_t N = targets.size();
  const int64_t B = targets[0].pts3d.size(0);
  RelativePoseLoss out;
  std::vector<torch::Tensor> self_gt(N), cross_gt(N), w_self(N), w_cross(N), valid(N);
  torch::Tensor inv0;
  {
    torch::NoGradGuard no_grad;
    inv0 = torch::inverse(targets[0].camera_pose);
    for (size_t v = 0; v < N; ++v) {
      self_gt[v] = Transform(torch::inverse(targets[v].camera_pose), targets[v].pts3d);
      cross_gt[v] = Transform(inv0, targets[v].pts3d);
      valid[v] = targets[v].valid.to(torch::kFloat32);
      w_self[v] = torch::log(predictions[v].conf_self.detach()).clamp_min(1e-3);
      w_cross[v] = torch::log(predictions[v].conf_other.detach()).clamp_min(1e-3);
    }
    // Normalisers: confidence-weighted mean distance over the self and cross maps of all views.
    const auto normaliser = [&](bool gt) {
      torch::Tensor num = torch::zeros({B}), den = torch::zeros({B});
      for (size_t v = 0; v < N; ++v) {
        const torch::Tensor ps = gt ? self_gt[v] : predictions[v].pts3d_self.detach();
        const torch::Tensor pc = gt ? cross_gt[v] : predictions[v].pts3d_other.detach();
        const torch::Tensor ws = w_self[v] * valid[v], wc = w_cross[v] * valid[v];
        num = num + (ws * ps.norm(2, -1)).sum({1, 2}) + (wc * pc.norm(2, -1)).sum({1, 2});
        den = den + ws.sum({1, 2}) + wc.sum({1, 2});
      }
      return (num / (den + 1e-8)).clamp_min(1e-8).clamp_min(1e-3);
    };
    out.nf_gt = normaliser(true);
    out.nf_pred = normaliser(false);
    // Scale S on the resampled valid self points.
    std::vector<double> scale_raw(static_cast<size_t>(B));
    std::vector<torch::Tensor> ap, ag, aw;
    for (int64_t b = 0; b < B; ++b) {
      std::vector<torch::Tensor> xs, ys, ws;
      for (size_t v = 0; v < N; ++v) {
        const torch::Tensor gt = self_gt[v][b] / out.nf_gt[b];                       // [H, W, 3]
        const torch::Tensor pr = predictions[v].pts3d_self[b].detach() / out.nf_pred[b];
        const torch::Tensor val = valid[v][b];
        const torch::Tensor z = gt.select(-1, 2);
        const torch::Tensor m = (z * val).mean() / (val.mean() + 1e-7);
        const torch::Tensor weight = 1.0 / (torch::max(z, 0.1 * m) + 1e-6);
        const torch::Tensor mask = targets[v].valid[b].to(torch::kBool);
        xs.push_back(pr.index({mask}));
        ys.push_back(gt.index({mask}));
        ws.push_back(weight.index({mask}));
      }
      const torch::Tensor x = torch::cat(xs), y = torch::cat(ys), w = torch::cat(ws);
      const int64_t n = x.size(0);
      SCAL3R_THROW_CHECK(n > 0) << "relative-pose loss: sample " << b << " has no valid pixel";
      // Nearest 1-D resampling to align_points entries, index in float32 as PyTorch computes it.
      std::vector<int64_t> idx(static_cast<size_t>(options.align_points));
      const float step = static_cast<float>(n) / static_cast<float>(options.align_points);
      for (int64_t j = 0; j < options.align_points; ++j) {
        idx[static_cast<size_t>(j)] = std::min<int64_t>(static_cast<int64_t>(std::floor(static_cast<float>(j) * step)), n - 1);
      }
      const torch::Tensor index = torch::tensor(idx, torch::kLong);
      const torch::Tensor xr = x.index_select(0, index), yr = y.index_select(0, index), wr = w.index_select(0, index);
      ap.push_back(xr);
      ag.push_back(yr);
      aw.push_back(wr);
      scale_raw[static_cast<size_t>(b)] = WeightedL1Scale(xr.reshape({-1}), yr.reshape({-1}),
                                                          wr.unsqueeze(1).expand({wr.size(0), 3}).reshape({-1}));
    }
    out.align_pred = torch::stack(ap);
    out.align_gt = torch::stack(ag);
    out.align_weight = torch::stack(aw);
    out.scale_raw = torch::tensor(std::vector<float>(scale_raw.begin(), scale_raw.end()));
    out.scale = torch::where(out.scale_raw <= 0, -out.scale_raw, out.scale_raw);
  }

  // GT poses relative to view 0 (translation normalised, rotation through quaternions).
  std::vector<std::vector<Eigen::Matrix3f>> R(N, std::vector<Eigen::Matrix3f>(static_cast<size_t>(B)));
  std::vector<std::vector<Eigen::Vector3f>> t(N, std::vector<Eigen::Vector3f>(static_cast<size_t>(B)));
  {
    torch::NoGradGuard no_grad;
    for (size_t v = 0; v < N; ++v) {
      const torch::Tensor rel = torch::matmul(inv0, targets[v].camera_pose);
      for (int64_t b = 0; b < B; ++b) {
        const Eigen::Matrix4f m = ToEigen(rel[b]);
        R[v][static_cast<size_t>(b)] = QuaternionRoundTrip(m.topLeftCorner<3, 3>());
        t[v][static_cast<size_t>(b)] = m.topRightCorner<3, 1>() / out.nf_gt[b].item<float>();
      }
    }
  }
  std::vector<torch::Tensor> pair_t, pair_r, gt_t, gt_r, pr_t;
  for (size_t i = 1; i < N; ++i) {
    const ViewPrediction& p = predictions[i];
    SCAL3R_THROW_CHECK(p.relative_poses.defined() && p.relative_poses.size(1) == static_cast<int64_t>(p.references.size()))
        << "view " << i << ": relative poses do not match its " << p.references.size() << " references";
    for (size_t k = 0; k < p.references.size(); ++k) {
      const int64_t r = p.references[k];
      SCAL3R_THROW_CHECK(r >= 0 && static_cast<size_t>(r) < i) << "view " << i << ": reference " << r << " is not an earlier view";
      for (int64_t b = 0; b < B; ++b) {
        const size_t bs = static_cast<size_t>(b);
        const Eigen::Matrix3f Rg = R[i][bs].transpose() * R[static_cast<size_t>(r)][bs];
        const Eigen::Vector3f tg = R[i][bs].transpose() * (t[static_cast<size_t>(r)][bs] - t[i][bs]);
        const torch::Tensor Rgt = torch::from_blob(const_cast<float*>(Eigen::Matrix<float, 3, 3, Eigen::RowMajor>(Rg).data()), {3, 3}).clone();
        const torch::Tensor tgt = torch::tensor({tg(0), tg(1), tg(2)});
        const torch::Tensor T = p.relative_poses[b][static_cast<int64_t>(k)].to(torch::kFloat32).cpu();
        const torch::Tensor tp = T.narrow(0, 0, 3).select(1, 3) * (out.scale[b] / out.nf_pred[b].clamp_min(1e-3));
        const torch::Tensor Rp = T.narrow(0, 0, 3).narrow(1, 0, 3);
        pair_t.push_back(((tp - tgt).abs() / tgt.norm().clamp_min(1e-4)).mean());
        const torch::Tensor cos = ((Rp * Rgt).sum() - 1.0) / 2.0;
        pair_r.push_back(torch::acos(cos.clamp(-1.0 + 1e-6, 1.0 - 1e-6)));
        gt_t.push_back(tgt);
        gt_r.push_back(Rgt);
        pr_t.push_back(tp.detach());
        out.pairs.push_back({static_cast<int64_t>(i), static_cast<int64_t>(k), b});
      }
    }
  }
  SCAL3R_THROW_CHECK(!pair_t.empty()) << "relative-pose loss: no supervised (view, reference) pair";
  out.pair_trans = torch::stack(pair_t);
  out.pair_rot = torch::stack(pair_r);
  out.gt_rel_trans = torch::stack(gt_t);
  out.gt_rel_rot = torch::stack(gt_r);
  out.pred_rel_trans_scaled = torch::stack(pr_t);
  out.trans = out.pair_trans.mean();
  out.rot = out.pair_rot.mean();
  out.total = options.trans_weight * out.trans + options.rot_weight * out.rot;
  return out;
}

}  // namespace train
}  // namespace scal3r
