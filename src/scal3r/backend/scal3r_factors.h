// The factors the Scal3R reference puts into its pose graph (scal3r-cut3r.md section 3), as
// PoseGraphFactor builders (gtsam residuals, sigmas in [rot x3, trans x3] order).
#pragma once

#include <optional>

#include "scal3r/backend/pose_graph.h"

namespace scal3r {

struct RelativePoseNoise {
  double sigma_rot_base = 0.5;    // rad, at gap 1
  double sigma_trans_base = 0.5;  // translation units, at gap 1
  double gap_power = 0.5;         // sigma = base * gap^power
  double huber_k = 1.345;
};

// The relative pose predicted for current frame `cur` and reference `ref`, cur_from_ref =
// inv(c2w_cur) c2w_ref, as a between factor on (x_ref, x_cur) with measurement
// inv(cur_from_ref); sigma = base * gap^0.5 * sigma_scale, gap = |cur - ref| (>= 1), Huber.
PoseGraphFactor RelativePoseFactor(node_t ref, node_t cur, const Rigid3d& cur_from_ref,
                                   double sigma_scale = 1.0,
                                   const RelativePoseNoise& noise = RelativePoseNoise());

// The identity edge the reference adds across a state reset (overlap view) or when no relative
// pose is available: sigma 5e-4 on all axes (0.001 x 0.5), with Huber.
PoseGraphFactor IdentityFactor(node_t previous, node_t cur,
                               const RelativePoseNoise& noise = RelativePoseNoise());

// A loop edge from a re-injected old keyframe: rejected (nullopt) when the predicted rotation
// exceeds max_angle_deg (45) or the translation max_translation (20); otherwise gap 1, Huber.
std::optional<PoseGraphFactor> LoopFactor(node_t ref, node_t cur, const Rigid3d& cur_from_ref,
                                          double max_angle_deg = 45.0,
                                          double max_translation = 20.0,
                                          const RelativePoseNoise& noise = RelativePoseNoise());

// The weak prior for a node that got no other factor: sigmas [0.5 x3, 2.0 x3], no kernel.
PoseGraphFactor WeakPrior(node_t id, const Rigid3d& world_from_cam);

// A prior on a node's pose with the given sigmas (rotation rad, translation), no kernel.
PoseGraphFactor PosePrior(node_t id, const Rigid3d& world_from_cam, double sigma_rot, double sigma_trans);

// The anchor of the first node: sigma 1e-6 on all axes.
PoseGraphFactor AnchorPrior(node_t id, const Rigid3d& world_from_cam);

}  // namespace scal3r
