// The reference's loop-candidate logic (scal3r-cut3r.md section 4): for each keyframe, query the
// place index, keep candidates far enough in time, above the similarity threshold and not
// suppressed by an accepted pair nearby (NMS), the best `max_loops_per_frame`; then add the
// keyframe. Frames are view indices.
#pragma once

#include <functional>
#include <memory>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "scal3r/mapping/place_index.h"
#include "scal3r/util/types.h"

namespace scal3r {

struct LoopDetectorOptions {
  double similarity_threshold = 0.85;  // accept scores strictly above this
  int temporal_gap = 300;              // skip candidates with |t - past| <= gap (frames). >= 0.
  int max_loops_per_frame = 1;         // >= 1
  int nms_window = 50;                 // suppress within this many frames of an accepted pair. >= 0
  int num_init_frames = 0;             // frames t < this are neither added nor queried. >= 0
  PlaceIndexOptions index;

  bool Check() const;
};

struct LoopCandidate {
  frame_t query_frame = 0;
  frame_t past_frame = 0;
  float similarity = 0.0f;
};

class LoopDetector {
 public:
  explicit LoopDetector(const LoopDetectorOptions& options);
  // Keyframe `frame` with its descriptor: the accepted candidates (best first), then the frame
  // joins the index. Init frames return nothing and are not added. `in_archive` (when given) says
  // whether a past keyframe's pose token is still archived; a candidate outside it is dropped,
  // as the reference only re-injects archived keyframes.
  std::vector<LoopCandidate> ProcessKeyframe(frame_t frame, const Eigen::VectorXf& descriptor,
                                             const std::function<bool(frame_t)>& in_archive = nullptr);
  // The accepted past keyframes waiting to be injected as extra references of the next view;
  // taking them clears the list.
  std::vector<frame_t> TakePendingReferences();
  int64_t num_indexed() const { return index_->size(); }
  // The index and the accepted pairs into a run checkpoint, and back.
  void Save(BinaryWriter& w) const;
  void Load(BinaryReader& r);

 private:
  LoopDetectorOptions options_;
  std::unique_ptr<PlaceIndex> index_;
  std::vector<std::pair<frame_t, frame_t>> accepted_;
  std::vector<frame_t> pending_;
};

}  // namespace scal3r
