// Building a CUT3R / Scal3R-CUT3R model from a checkpoint alone: hyperparameters from its model
// string and tensor shapes, weights loaded strictly (every parameter from the file, every file
// tensor used or explicitly ignored, shapes equal), with the reference's load rules.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/nn/cut3r_model.h"
#include "scal3r/nn/state_dict.h"

namespace scal3r {
namespace nn {

struct Cut3rLoadOptions {
  // Use this model string instead of the checkpoint's (e.g. for a safetensors file without one).
  std::string model_string;
  torch::Device device = torch::kCPU;
  // Leave negative RoPE positions unrotated (Scal3R's pure-PyTorch fallback) instead of the
  // compiled kernel's rotation by a negative angle (the default, which the fixtures use).
  bool rope_identity_for_negative = false;
  // Training from a plain CUT3R checkpoint: relative_pose_token, prev_pose_proj and the relative
  // pose head may be missing from the file; they are then initialised as the reference does
  // (token N(0, 1) * 0.02 from torch's generator, the MLPs with PyTorch's default init).
  bool allow_missing_relative_pose = false;
};

struct LoadedCut3r {
  Cut3rModel model{nullptr};
  Cut3rConfig config;
  std::string model_string;
  std::vector<std::string> copied_keys;   // parameters filled by a load rule (dec_blocks_state)
  bool initialised_relative_pose = false;  // the relative-pose tensors were not in the file
};

LoadedCut3r LoadCut3r(const std::filesystem::path& path,
                      const Cut3rLoadOptions& options = Cut3rLoadOptions());
LoadedCut3r LoadCut3r(const Checkpoint& checkpoint,
                      const Cut3rLoadOptions& options = Cut3rLoadOptions());

}  // namespace nn
}  // namespace scal3r
