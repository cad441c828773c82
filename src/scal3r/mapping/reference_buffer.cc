#include "scal3r/mapping/reference_buffer.h"

#include <algorithm>

#include "scal3r/util/logging.h"

namespace scal3r {

bool ReferenceBufferOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(kf_window, 1);
  SCAL3R_CHECK_OPTION_GE(nkf_buffer_size, 0);
  SCAL3R_CHECK_OPTION_GE(max_ref_frames, 1);
  return true;
}

ReferenceBuffer::ReferenceBuffer(const ReferenceBufferOptions& options) : options_(options) {
  SCAL3R_THROW_CHECK(options_.Check()) << "invalid ReferenceBufferOptions";
}

ReferenceSelection ReferenceBuffer::Select(frame_t view) {
  ReferenceSelection s;
  s.buffer_at_query = buffer_;
  if (view == 0) return s;
  std::vector<frame_t> refs;
  for (const frame_t b : buffer_) {
    if (b < view) refs.push_back(b);
  }
  // (a) loop entries injected for the previous view leave the buffer (refs were taken before).
  for (const frame_t loop : injected_) {
    const auto it = std::find(buffer_.begin(), buffer_.end(), loop);
    if (it != buffer_.end()) buffer_.erase(it);
  }
  injected_.clear();
  // (b) pending loops: inject archived entries not in the buffer.
  for (const frame_t loop : pending_loops_) {
    if (std::find(buffer_.begin(), buffer_.end(), loop) == buffer_.end() && InArchive(loop)) {
      buffer_.push_back(loop);
      injected_.push_back(loop);
    }
    if (std::find(refs.begin(), refs.end(), loop) == refs.end()) refs.push_back(loop);
    s.loop_references.push_back(loop);
  }
  pending_loops_.clear();
  // (d) the cap keeps the last entries (loop references come last).
  if (static_cast<int>(refs.size()) > options_.max_ref_frames) {
    refs.erase(refs.begin(), refs.end() - options_.max_ref_frames);
  }
  s.requested = refs;
  for (auto it = refs.rbegin(); it != refs.rend(); ++it) {
    if (std::find(buffer_.begin(), buffer_.end(), *it) != buffer_.end()) s.model_order.push_back(*it);
  }
  return s;
}

void ReferenceBuffer::Append(frame_t view) { buffer_.push_back(view); }

void ReferenceBuffer::Prune(const std::set<frame_t>& keyframes) {
  std::vector<frame_t> kf, nkf;
  for (const frame_t b : buffer_) {
    const bool is_kf = keyframes.count(b) > 0 ||
                       std::find(injected_.begin(), injected_.end(), b) != injected_.end();
    if (is_kf) {
      archive_.insert(b);
      kf.push_back(b);
    } else {
      nkf.push_back(b);
    }
  }
  std::vector<frame_t> kept;
  const size_t nk = std::min(kf.size(), static_cast<size_t>(options_.kf_window));
  kept.insert(kept.end(), kf.end() - static_cast<long>(nk), kf.end());
  if (options_.nkf_buffer_size > 0) {
    const size_t nn = std::min(nkf.size(), static_cast<size_t>(options_.nkf_buffer_size));
    kept.insert(kept.end(), nkf.end() - static_cast<long>(nn), nkf.end());
    if (!buffer_.empty()) kept.push_back(buffer_.back());
  }
  std::sort(kept.begin(), kept.end());
  kept.erase(std::unique(kept.begin(), kept.end()), kept.end());
  buffer_ = kept;
}

void ReferenceBuffer::Save(BinaryWriter& w) const {
  w.Tag("reference_buffer");
  w.PutVector(buffer_);
  w.PutSet(archive_);
  w.PutVector(pending_loops_);
  w.PutVector(injected_);
}

void ReferenceBuffer::Load(BinaryReader& r) {
  r.Expect("reference_buffer");
  buffer_ = r.GetVector<frame_t>();
  archive_ = r.GetSet<frame_t>();
  pending_loops_ = r.GetVector<frame_t>();
  injected_ = r.GetVector<frame_t>();
}

}  // namespace scal3r
