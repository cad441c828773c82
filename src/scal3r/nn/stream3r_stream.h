// One STream3R stream: the KV caches of a video, advanced one frame at a time with the same
// Step / Commit / Discard / Reset interface as Cut3rStream. A step leaves its caches pending;
// Commit adopts them (trimmed to the anchor frame + the last `window` frames in window mode),
// Discard keeps the caches from before the step (the reference's keyframe-only cache restores
// its snapshot), Reset empties them (the next frame is an anchor).
#pragma once

#include <vector>

#include <torch/torch.h>

#include "scal3r/nn/stream3r_model.h"
#include "scal3r/util/binary_archive.h"

namespace scal3r {
namespace nn {

struct Stream3rStreamOptions {
  int64_t window = 0;  // 0: causal (keep every frame); else anchor + last `window` frames
  bool record_intermediates = false;
  bool compute_maps = true;  // run the DPT heads
  bool Check() const;
};

class Stream3rStream {
 public:
  explicit Stream3rStream(Stream3rModel model, const Stream3rStreamOptions& options = Stream3rStreamOptions());

  // image: [B, 3, H, W] in [0, 1]; reference_tokens: camera tokens [B, 2C] of the references,
  // k = 0 first. The caller caps their number (the reference's max_ref_frames).
  Stream3rFrameOutput Step(const torch::Tensor& image, const std::vector<torch::Tensor>& reference_tokens,
                           Stream3rTimings* timings = nullptr);
  void Commit();
  void Discard();
  void Reset();

  const Stream3rCache& cache() const { return cache_; }
  void Restore(const Stream3rCache& cache) { cache_ = cache; }
  int64_t num_steps() const { return num_steps_; }
  // The caches and counters into a run checkpoint (between frames), and back: each cache buffer
  // with its spare capacity, so that the attention reads the same layout.
  void Save(BinaryWriter& w) const;
  void Load(BinaryReader& r);

 private:
  Stream3rModel model_;
  Stream3rStreamOptions options_;
  Stream3rCache cache_, pending_;
  bool has_pending_ = false;
  int64_t tokens_per_frame_ = 0;
  int64_t num_steps_ = 0;
};

}  // namespace nn
}  // namespace scal3r
