// The reference's pose-token buffer and reference selection (scal3r-cut3r.md sections 2.3, 2.4):
// which earlier views a frame queries, how the buffer is pruned to the last keyframes (and
// non-keyframes), the archive of keyframes for loop re-injection, and resets. Views are indices
// (reset overlap views included); the camera tokens themselves live with the caller.
#pragma once

#include <set>
#include <vector>

#include "scal3r/util/binary_archive.h"
#include "scal3r/util/types.h"

namespace scal3r {

struct ReferenceBufferOptions {
  int kf_window = 4;        // keyframe entries kept after pruning. >= 1
  int nkf_buffer_size = 0;  // non-keyframe entries kept (and the newest entry) when > 0. >= 0
  int max_ref_frames = 4;   // references per view (the cap keeps the last ones). >= 1

  bool Check() const;
};

struct ReferenceSelection {
  std::vector<frame_t> buffer_at_query;  // buffer when the view asked
  std::vector<frame_t> requested;        // after loop injection and the cap, ascending
  std::vector<frame_t> model_order;      // what the model queries: reversed, present entries only
  std::vector<frame_t> loop_references;  // injected loop keyframes among them
};

class ReferenceBuffer {
 public:
  explicit ReferenceBuffer(const ReferenceBufferOptions& options);

  // Step 3 of the per-view loop: the references of `view`.
  ReferenceSelection Select(frame_t view);
  // Step 5: the view's camera token joins the buffer.
  void Append(frame_t view);
  // Step 7: archive keyframe entries, keep the last kf_window keyframes (+ non-keyframes).
  void Prune(const std::set<frame_t>& keyframes);
  // Step 9 after a reset view: the buffer empties (the archive stays).
  void Reset() { buffer_.clear(); }
  // An accepted loop: the old keyframe becomes a reference of the next view.
  void AddLoopCandidate(frame_t past) { pending_loops_.push_back(past); }

  // The buffer, archive and pending loop entries into a run checkpoint, and back.
  void Save(BinaryWriter& w) const;
  void Load(BinaryReader& r);

  const std::vector<frame_t>& indices() const { return buffer_; }
  bool InArchive(frame_t view) const { return archive_.count(view) > 0; }

 private:
  ReferenceBufferOptions options_;
  std::vector<frame_t> buffer_;  // ascending, except a temporarily injected loop entry at the end
  std::set<frame_t> archive_;
  std::vector<frame_t> pending_loops_;
  std::vector<frame_t> injected_;  // loop entries injected for the last view
};

}  // namespace scal3r
