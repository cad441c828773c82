#include "scal3r/mapping/loop_detector.h"

#include <algorithm>
#include <cstdlib>

#include "scal3r/util/logging.h"

namespace scal3r {

bool LoopDetectorOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(temporal_gap, 0);
  SCAL3R_CHECK_OPTION_GE(max_loops_per_frame, 1);
  SCAL3R_CHECK_OPTION_GE(nms_window, 0);
  SCAL3R_CHECK_OPTION_GE(num_init_frames, 0);
  return index.Check();
}

LoopDetector::LoopDetector(const LoopDetectorOptions& options) : options_(options) {
  SCAL3R_THROW_CHECK(options_.Check()) << "invalid LoopDetectorOptions";
  index_ = PlaceIndex::Create(options_.index);
}

std::vector<LoopCandidate> LoopDetector::ProcessKeyframe(frame_t frame, const Eigen::VectorXf& descriptor,
                                                         const std::function<bool(frame_t)>& in_archive) {
  std::vector<LoopCandidate> accepted;
  if (frame < options_.num_init_frames) return accepted;
  const int k = std::max(20, 4 * options_.max_loops_per_frame);
  std::vector<LoopCandidate> survivors;
  for (const PlaceMatch& match : index_->Query(descriptor, k)) {
    const frame_t past = match.keyframe_id;
    if (std::llabs(frame - past) <= options_.temporal_gap) continue;
    if (match.similarity <= options_.similarity_threshold) continue;
    bool suppressed = false;
    for (const auto& [q, p] : accepted_) {
      if (std::llabs(frame - q) < options_.nms_window && std::llabs(past - p) < options_.nms_window) {
        suppressed = true;
        break;
      }
    }
    if (!suppressed) survivors.push_back({frame, past, match.similarity});
  }
  std::stable_sort(survivors.begin(), survivors.end(),
                   [](const LoopCandidate& a, const LoopCandidate& b) { return a.similarity > b.similarity; });
  for (const LoopCandidate& c : survivors) {
    if (static_cast<int>(accepted.size()) >= options_.max_loops_per_frame) break;
    accepted_.emplace_back(c.query_frame, c.past_frame);
    if (in_archive && !in_archive(c.past_frame)) continue;
    accepted.push_back(c);
    pending_.push_back(c.past_frame);
  }
  index_->Add(frame, descriptor);
  return accepted;
}

std::vector<frame_t> LoopDetector::TakePendingReferences() {
  std::vector<frame_t> pending;
  pending.swap(pending_);
  return pending;
}

void LoopDetector::Save(BinaryWriter& w) const {
  w.Tag("loop_detector");
  index_->Save(w);
  w.Put<uint64_t>(accepted_.size());
  for (const auto& [q, p] : accepted_) {
    w.Put(q);
    w.Put(p);
  }
  w.PutVector(pending_);
}

void LoopDetector::Load(BinaryReader& r) {
  r.Expect("loop_detector");
  index_->Load(r);
  accepted_.clear();
  const uint64_t n = r.GetCount(2 * sizeof(frame_t));
  for (uint64_t i = 0; i < n; ++i) {
    const frame_t q = r.Get<frame_t>();
    accepted_.emplace_back(q, r.Get<frame_t>());
  }
  pending_ = r.GetVector<frame_t>();
}

}  // namespace scal3r
