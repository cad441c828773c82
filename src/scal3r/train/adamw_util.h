// What both trainers (train/trainer.h, train/loop_training.h) share around their AdamW step:
// gradient-norm clipping, and what they write into and read back from a resumable safetensors
// checkpoint: each trainable tensor as "param/<name>" and its AdamW moments as "exp_avg/<name>"
// and "exp_avg_sq/<name>", with the optimiser's step count kept by the caller in the checkpoint's
// JSON metadata.
#pragma once

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <torch/torch.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/io/safetensors.h"

namespace scal3r {
namespace train {

// As in backbone_training.h (the same alias).
using NamedTensors = std::vector<std::pair<std::string, torch::Tensor>>;

struct GradientClip {
  double norm = 0.0;  // the 2-norm of the per-tensor gradient 2-norms, before clipping
  double coef = 1.0;  // the factor the gradients were multiplied by
};

// torch's clip_grad_norm_: every gradient of `tensors` times min(1, max_norm / (norm + 1e-6));
// max_norm <= 0: nothing is scaled. Throws scal3r::Error when no tensor has a gradient, or naming
// `step` when the norm is not finite.
GradientClip ClipGradientNorm(const NamedTensors& tensors, double max_norm, int64_t step);

// The entries of `tensors` and their moments (tensors AdamW has not stepped yet have none); the
// optimiser's step count goes to *adam_steps (0 before the first step).
std::vector<SafetensorsEntry> AdamWCheckpointEntries(const NamedTensors& tensors, const torch::optim::AdamW& optimizer,
                                                     int64_t* adam_steps);

// Copies "param/<name>" into each tensor and, when adam_steps > 0 and both moments are stored,
// installs them as the optimiser's state. Throws scal3r::Error naming `path` and the key for a
// missing tensor or another shape.
void RestoreAdamWCheckpoint(const Checkpoint& checkpoint, const std::filesystem::path& path,
                            const NamedTensors& tensors, int64_t adam_steps, torch::optim::AdamW* optimizer);

}  // namespace train
}  // namespace scal3r
