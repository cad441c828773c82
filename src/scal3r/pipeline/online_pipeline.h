// The online reconstruction loop of Scal3R (paper Algorithm 1; scal3r-cut3r.md sections 2-4), in
// the reference's per-view order: references from the pose-token buffer (with loop
// re-injection), the backbone with relative-pose queries, chaining, the online pose graph, the
// keyframe decision by 3-D overlap, loop queries on keyframes, buffer pruning, keyframe-gated
// state commits, and resets.
#pragma once

#include <map>
#include <memory>
#include <optional>
#include <set>
#include <vector>

#include <torch/torch.h>

#include "scal3r/backend/online_pose_graph.h"
#include "scal3r/backend/scal3r_factors.h"
#include "scal3r/geometry/rigid3.h"
#include "scal3r/mapping/keyframe_selector.h"
#include "scal3r/mapping/loop_detector.h"
#include "scal3r/mapping/reference_buffer.h"
#include "scal3r/nn/backbone.h"
#include "scal3r/nn/loop_descriptor.h"

namespace scal3r {

// A [4, 4] pose tensor (any float dtype or device) as a Rigid3d.
Rigid3d RigidFromTensor(const torch::Tensor& T);

struct OnlinePipelineOptions {
  ReferenceBufferOptions buffer;
  KeyframeSelectorOptions keyframes;
  int subsample = 4;  // keyframe geometry uses every subsample-th row and column. >= 1
  bool enable_pgo = true;
  OnlinePoseGraphOptions pgo;
  RelativePoseNoise noise;
  // Keyframe-gated state writes: automatic = on for more than 60 views (relative-pose mode).
  enum class Gate { kAuto, kOn, kOff };
  Gate gate = Gate::kAuto;
  bool enable_loop_closure = false;
  LoopDetectorOptions loop;
  int descriptor_size = 336;
  // STream3R's variant (stream3r.md 3.6): loop and identity factors without the Huber kernel, loops without the
  // rotation/translation gate; initial values from the backbone's own pose (segment world) and,
  // with global_prior_sigma > 0, a prior with that sigma on every view after the first.
  bool loop_robust = true;
  bool loop_gate = true;
  bool global_pose_init = false;
  double global_prior_sigma = 0.0;
  // STream3R's loop descriptor sees [0, 1] images through its [-1, 1] -> [0, 1] mapping, i.e.
  // contrast-halved [0.5, 1] images (stream3r.md 3.7); true replicates that.
  bool loop_contrast_quirk = false;
  // false (default): the camera token and the chain / pose-graph histories of a view leave memory
  // once no later view can read them (it left the reference buffer and is no keyframe: only buffer
  // entries and archived keyframes are ever references, the newest view is chained from);
  // the results are the same. true keeps every view's (the earlier behaviour, for comparison).
  bool keep_all_state = false;
  // The pose graph keeps every view of the last this many; an older non-keyframe leaves it as a
  // fixed offset to the latest keyframe before it (OnlinePoseGraph::Retire: its measurements are
  // re-expressed on that keyframe where they are the only link, else dropped), so that its size
  // grows with the keyframes only. 0 (or keep_all_state): every view stays, as the reference does.
  // Sequences shorter than this run as if it were 0.
  int pgo_full_views = 1000;

  bool Check() const;
};

struct ViewResult {
  frame_t view = 0;
  ReferenceSelection references;
  nn::BackboneFrame frame;       // backbone outputs
  Rigid3d chain_world_from_cam;  // pure chain
  Rigid3d world_from_cam;        // online estimate (PGO) or the chain without PGO
  KeyframeDecision keyframe;
  std::vector<LoopCandidate> loops;
  bool state_committed = false;
  double forward_s = 0.0, keyframe_s = 0.0, pgo_s = 0.0, loop_s = 0.0;
  double descriptor_s = 0.0;  // the loop descriptor's network, part of loop_s (the rest: the search)
  // The first backbone output of this view holding a NaN or Inf ("relative_poses", "camera_token",
  // "points_cam", "conf_cam", "keyframe_points", "keyframe_conf", "world_from_cam"; not the
  // predicted intrinsics, which only cameras.json reads), empty when all are finite. Such a view is dropped: its measurements never reach the pose graph
  // (its node is tied to the previous view by the identity factor, so its pose is the previous
  // one's), it is no reference, keyframe or loop query, and it writes no state.
  std::string non_finite;
};

// The first output of `frame` holding a NaN or Inf (ViewResult::non_finite's names), or "".
std::string FirstNonFiniteOutput(const nn::BackboneFrame& frame);

class OnlinePipeline {
 public:
  // expected_views: the sequence length, for the automatic gate rule (0 if unknown: gate off).
  OnlinePipeline(std::shared_ptr<nn::Backbone> backbone, const OnlinePipelineOptions& options,
                 int64_t expected_views, nn::LoopDescriptorModel loop_model = nn::LoopDescriptorModel(nullptr));
  // A CUT3R model with the default stream options.
  OnlinePipeline(nn::Cut3rModel model, const OnlinePipelineOptions& options, int64_t expected_views,
                 nn::LoopDescriptorModel loop_model = nn::LoopDescriptorModel(nullptr));

  // One view: image [1, 3, H, W] in [-1, 1]; reset: the view is flagged reset (state, memory and
  // buffer clear after it); update: the view may write the state.
  ViewResult ProcessView(const torch::Tensor& image, bool reset = false, bool update = true);

  // Finishes the pose graph and returns the final pose of every view processed; `rejected_factors`
  // (if given): how many factors the final solve's outlier rejection left out (pgo.finalize.reject_above).
  std::vector<Rigid3d> Finalize(int* rejected_factors = nullptr);

  // The current estimate of every view processed so far: the pose graph's (which later views,
  // global solves and loop closures go on refining) or the online poses without PGO.
  std::vector<Rigid3d> CurrentPoses() const;

  // Everything the next views read (the backbone's memory, the buffer and archive, camera tokens,
  // histories, keyframe points, the loop index, the pose graph) into a run checkpoint between
  // views, and back into a pipeline built with the same backbone, options and expected_views
  // that has processed no view (tokens go to `device`). The views after Load then give the results
  // an uninterrupted pipeline gives, bit for bit on CPU with the same thread count and
  // synchronous global solves (pgo.background false; a background solve lands at a moment the
  // wall clock decides, in an uninterrupted run too).
  void SaveState(BinaryWriter& w) const;
  void LoadState(BinaryReader& r, const torch::Device& device);

  const std::set<frame_t>& keyframes() const { return keyframes_; }
  // The online estimate of every view when it was processed (ViewResult::world_from_cam).
  const std::vector<Rigid3d>& online_poses() const { return online_; }
  int64_t num_views() const { return next_view_; }
  // Views whose camera token is held (OnlinePipelineOptions::keep_all_state).
  size_t held_tokens() const { return tokens_.size(); }
  size_t held_token_bytes() const;  // the memory they hold (their storages)
  size_t held_histories() const { return chain_.size() + pgo_history_.size(); }
  // Views in the pose graph (OnlinePipelineOptions::pgo_full_views); 0 without PGO.
  size_t graph_views() const { return graph_ ? graph_->estimates().size() : 0; }
  size_t graph_factors() const { return graph_ ? graph_->num_factors() : 0; }

 private:
  // The rest of ProcessView for a view with a non-finite output (ViewResult::non_finite).
  void DropView(frame_t t, bool reset, ViewResult* r);
  // The end of every view (steps 8-9 and forgetting): the state written or dropped, the reset,
  // then ForgetUnreachable.
  void EndView(frame_t t, bool commit, bool reset);
  // Forgets what no later view can read (keep_all_state false).
  void ForgetUnreachable(frame_t t);

  OnlinePipelineOptions options_;
  std::shared_ptr<nn::Backbone> backbone_;
  nn::LoopDescriptorModel loop_model_;
  ReferenceBuffer buffer_;
  KeyframeSelector selector_;
  std::unique_ptr<LoopDetector> loop_detector_;
  std::unique_ptr<OnlinePoseGraph> graph_;
  bool gate_ = false;
  frame_t next_view_ = 0;
  std::map<frame_t, torch::Tensor> tokens_;         // camera token per view ([1, D]), kept for archive
  std::map<frame_t, Rigid3d> chain_, pgo_history_;  // pure chain, PGO-refined history
  std::vector<Rigid3d> online_;                     // per view
  std::set<frame_t> keyframes_;
  // `_buffer_indices` of the reference: the buffer right after the previous view's pruning (a
  // reset empties the buffer but not this list); PGO read-back and keyframe syncing use it.
  std::vector<frame_t> last_pruned_;
  // Non-keyframe views that may still have a token or history entry (ForgetUnreachable's candidates).
  std::vector<frame_t> maybe_held_;
  std::set<frame_t> to_retire_;  // forgotten non-keyframes waiting to leave the pose graph
};

}  // namespace scal3r
