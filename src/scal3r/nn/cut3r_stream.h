// One CUT3R/Scal3R stream: the recurrent state and pose memory of a video, advanced one frame at
// a time. A step leaves the new state pending; the caller commits it (the frame updates the state)
// or discards it (a read-only frame, e.g. not a keyframe), and may reset to the initial state.
// With the TTT3R rule (state_update.h) the pending state is already the weighted blend of the
// new and the current state; the memory is always the new one.
#pragma once

#include <vector>

#include <torch/torch.h>

#include "scal3r/nn/cut3r_model.h"
#include "scal3r/nn/state_update.h"
#include "scal3r/util/binary_archive.h"

namespace scal3r {
namespace nn {

struct Cut3rStreamOptions {
  // Scal3R inference uses the learned pose token for frames flagged `reset` as well as for the
  // first frame; plain CUT3R only for the first frame.
  bool pose_token_on_reset = true;
  // Keep encoder/decoder intermediates in every step's output (tests, debugging).
  bool record_intermediates = false;
  // How Commit writes the state: CUT3R's replacement (default) or TTT3R's per-token blend.
  StateUpdateOptions state_update;
  // If set, every Step writes the wall-clock split of its forward pass here (benchmarks).
  Cut3rTimings* timings = nullptr;
};

class Cut3rStream {
 public:
  explicit Cut3rStream(Cut3rModel model, const Cut3rStreamOptions& options = Cut3rStreamOptions());

  // image: [B, 3, H, W] in [-1, 1] on the model's device. reference_tokens: final camera tokens
  // ([B, D]) of the reference frames, k = 0 first (the most recent). reset_flag: this frame is
  // flagged reset (selects the pose token, see options); the reset itself is Reset().
  Cut3rFrameOutput Step(const torch::Tensor& image, const std::vector<torch::Tensor>& reference_tokens,
                        bool reset_flag = false);
  // Adopt / drop the state and memory computed by the last Step.
  void Commit();
  void Discard();
  // Back to the initial state and memory (the step counter keeps counting).
  void Reset();

  struct Snapshot {
    torch::Tensor state, memory;
    int64_t num_steps = 0;
  };
  Snapshot Save() const { return {state_, memory_, num_steps_}; }
  void Restore(const Snapshot& snapshot);
  // The snapshot into a run checkpoint (between frames), and back.
  void Save(BinaryWriter& w) const;
  void Load(BinaryReader& r);

  const torch::Tensor& state() const { return state_; }          // [B, S, D]
  const torch::Tensor& memory() const { return memory_; }        // [B, M, 2D]
  const torch::Tensor& initial_state() const { return init_state_; }
  const torch::Tensor& initial_memory() const { return init_memory_; }
  int64_t num_steps() const { return num_steps_; }

 private:
  Cut3rModel model_;
  Cut3rStreamOptions options_;
  torch::Tensor init_state_, init_memory_, state_, memory_;
  torch::Tensor pending_state_, pending_memory_;
  int64_t num_steps_ = 0;
};

}  // namespace nn
}  // namespace scal3r
