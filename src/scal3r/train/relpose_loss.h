// Scal3R's training loss: the scale-aligned relative-pose loss of Regr3DPoseBatchList with
// use_relative_pose_loss (scal3r-cut3r.md section 5.3, in the order of
// ../shared/fixtures/train_tiny/README.md (c)): confidence-weighted normalisers of GT and
// predicted points, the Pi3-style weighted-L1 scale S on 4096 resampled self points, the
// relative L1 translation term and the geodesic rotation term, weights 1:1.
#pragma once

#include <array>
#include <vector>

#include <torch/torch.h>

namespace scal3r {
namespace train {

// Ground truth of one view for a batch of B samples.
struct ViewTarget {
  torch::Tensor pts3d;        // [B, H, W, 3] world points (from depth)
  torch::Tensor valid;        // [B, H, W] bool
  torch::Tensor camera_pose;  // [B, 4, 4] camera-to-world
  torch::Tensor sky;          // [B, H, W] bool: depth < 0 (CUT3R's own loss; unused here)
};

// What the model predicted for one view.
struct ViewPrediction {
  torch::Tensor pts3d_self, conf_self;    // [B, H, W, 3], [B, H, W] (camera frame)
  torch::Tensor pts3d_other, conf_other;  // [B, H, W, 3], [B, H, W] (view 0's frame)
  torch::Tensor relative_poses;           // [B, K, 4, 4] cur_from_ref; the only tensor with gradient
  std::vector<int64_t> references;        // view index of query k (k = 0 first)
};

struct RelativePoseLossOptions {
  double trans_weight = 1.0;
  double rot_weight = 1.0;
  int64_t align_points = 4096;  // points the scale is fitted on
  bool Check() const;
};

struct RelativePoseLoss {
  torch::Tensor total, trans, rot;      // scalars (total carries the gradient)
  torch::Tensor nf_gt, nf_pred;         // [B], clipped at 1e-3
  torch::Tensor scale_raw, scale;       // [B] (S before / after the sign flip)
  // Per supervised pair (view i >= 1, query k, sample b), in that order.
  std::vector<std::array<int64_t, 3>> pairs;
  torch::Tensor pair_trans, pair_rot;   // [P]
  torch::Tensor gt_rel_trans, gt_rel_rot;  // [P, 3], [P, 3, 3]
  torch::Tensor pred_rel_trans_scaled;      // [P, 3]
  // The resampled alignment points of each sample: [B, n, 3], [B, n, 3], [B, n].
  torch::Tensor align_pred, align_gt, align_weight;
};

// Throws scal3r::Error when the lists disagree in length or a reference is not an earlier view.
RelativePoseLoss ComputeRelativePoseLoss(const std::vector<ViewTarget>& targets,
                                         const std::vector<ViewPrediction>& predictions,
                                         const RelativePoseLossOptions& options = RelativePoseLossOptions());

// argmin_s sum w |s x - y| (weighted median of y / x after sign folding), x, y: [n], w: [n].
double WeightedL1Scale(const torch::Tensor& x, const torch::Tensor& y, const torch::Tensor& w);

}  // namespace train
}  // namespace scal3r
