// CUT3R's own training objective (stage 1/4: ConfLoss(Regr3DPose(L21, norm_mode='?avg_dis'),
// alpha=0.2) + RGBLoss(MSE)), as ../shared/docs/reference/cut3r-training.md sections 2-3 specify:
// GT self points (camera frame) and cross points (view 0's frame), the '?avg_dis' scale pooled over
// self and cross maps of all views with the *detached* predicted log-confidences as weights (metric
// samples keep the GT scale for the prediction), confidence-weighted L21 per view and term with
// sky pixels at a constant 2, the pose loss (translation by the point scale, quaternion w >= 0,
// weight 1, no clip), and the RGB MSE. Runs in float32 or float64; camera_only, depth_only and
// single_view samples (the BatchList variants) are not implemented.
#pragma once

#include <vector>

#include <torch/torch.h>

namespace scal3r {
namespace train {

// Ground truth of one view for B samples.
struct BackboneTarget {
  torch::Tensor pts3d;        // [B, H, W, 3] world points (from depth; anything where not valid)
  torch::Tensor valid;        // [B, H, W] bool: depth > 0 and finite points
  torch::Tensor sky;          // [B, H, W] bool: depth < 0 (or undefined: no sky)
  torch::Tensor camera_pose;  // [B, 4, 4] camera-to-world
  torch::Tensor img;          // [B, 3, H, W] in [-1, 1]
};

// The model's outputs for one view (after the heads' activations).
struct BackbonePrediction {
  torch::Tensor pts3d_self, conf_self;    // [B, H, W, 3] camera frame, [B, H, W] (c > 1)
  torch::Tensor pts3d_other, conf_other;  // [B, H, W, 3] view 0's frame, [B, H, W]
  torch::Tensor camera_pose;              // [B, 7]: t (3), q (w, x, y, z), camera-to-view-0
  torch::Tensor rgb;                      // [B, H, W, 3] in (-1, 1); undefined: no RGB term
};

struct Cut3rLossOptions {
  double alpha = 0.2;           // ConfLoss
  double sky_loss_value = 2.0;  // Regr3DPose's default

  bool Check() const;
};

struct Cut3rLoss {
  torch::Tensor total;       // conf_points + pose + rgb (scalar)
  torch::Tensor conf_points;  // (1/N) sum_i (C^self_i + C^cross_i)
  torch::Tensor pose, rgb;
  std::vector<torch::Tensor> terms;  // C_k: self terms of views 0..N-1, then cross terms
  torch::Tensor gt_scale, pred_scale;  // [B], after the 1e-3 floor
};

// `is_metric` [B] bool (view 0's flag). Throws scal3r::Error for mismatched views or shapes.
Cut3rLoss Cut3rTrainingLoss(const std::vector<BackboneTarget>& targets, const std::vector<BackbonePrediction>& predictions,
                            const torch::Tensor& is_metric, const Cut3rLossOptions& options = {});

// (t, q) of cam_from... pose encodings: [B, 4, 4] -> [B, 7] (t, then q = (w, x, y, z) normalised,
// w >= 0), as camera_to_pose_encoding does (no gradient).
torch::Tensor PoseEncoding(const torch::Tensor& pose);

}  // namespace train
}  // namespace scal3r
