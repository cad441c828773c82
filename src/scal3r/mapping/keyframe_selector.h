// Keyframe selection by 3-D overlap (MUSt3R-style), as the Scal3R reference's callback does it
// (scal3r-cut3r.md section 2.5): the points of the stored keyframes are kept in one exact k-d tree
// per direction bin (nanoflann); a view is a keyframe when the 85th percentile of its points'
// depth-normalised nearest-neighbour distances exceeds a threshold and its median confidence is
// high enough. The first frames are keyframes by definition.
#pragma once

#include <map>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "scal3r/geometry/rigid3.h"
#include "scal3r/util/binary_archive.h"
#include "scal3r/util/types.h"

namespace scal3r {

struct KeyframeSelectorOptions {
  // The first frames are keyframes unconditionally (no overlap test). >= 0.
  int num_init_frames = 5;
  // A later view is a keyframe when its overlap score exceeds this. > 0.
  double overlap_threshold = 0.1;
  // The score is this percentile of the per-point distances (k = ceil(p/100 n) - 1). (0, 100].
  double overlap_percentile = 85.0;
  // Points with confidence above this take part; the view's median confidence must exceed it.
  double min_confidence = 1.2;
  // Divide each distance by the point's depth (+1e-9).
  bool depth_normalize = true;
  // 2 -> 8 direction bins (polar x azimuth). >= 1.
  int quadrant_divider = 2;

  bool Check() const;
};

struct KeyframeDecision {
  bool is_keyframe = false;
  double overlap_score = 0.0;  // NaN for init frames; +inf when nothing is stored
  int64_t num_points = -1;     // points that entered the score (-1: not computed)
};

class KeyframeSelector {
 public:
  explicit KeyframeSelector(const KeyframeSelectorOptions& options);
  ~KeyframeSelector();

  // View `view` with its (already subsampled) points in its camera frame and their confidences,
  // its pose, the median confidence of its full map, and the views still in the reference
  // buffer (points of other non-init views are dropped first). A keyframe's points are stored.
  KeyframeDecision Process(frame_t view, const std::vector<Eigen::Vector3f>& points_in_cam,
                           const std::vector<float>& confidence, const Rigid3d& world_from_cam,
                           double median_confidence, const std::vector<frame_t>& buffer_views);

  // Views whose points are stored.
  std::vector<frame_t> stored_views() const;

  // The stored points into a run checkpoint, and back (the trees are rebuilt as they were).
  void Save(BinaryWriter& w) const;
  void Load(BinaryReader& r);

 private:
  struct StoredView {
    std::vector<std::vector<Eigen::Vector3d>> bins;  // world points per direction bin
    bool init = false;                               // init views are never dropped
  };
  class BinTrees;  // one nanoflann tree per bin over the stored points
  void RebuildTrees();

  KeyframeSelectorOptions options_;
  std::map<frame_t, StoredView> stored_;
  std::unique_ptr<BinTrees> trees_;
};

// torch.median of a list: the lower middle value for even counts.
double LowerMedian(std::vector<float> values);

}  // namespace scal3r
