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
};

struct LoadedCut3r {
  Cut3rModel model{nullptr};
  Cut3rConfig config;
  std::string model_string;
  std::vector<std::string> copied_keys;   // parameters filled by a load rule (dec_blocks_state)
};

LoadedCut3r LoadCut3r(const std::filesystem::path& path,
                      const Cut3rLoadOptions& options = Cut3rLoadOptions());
LoadedCut3r LoadCut3r(const Checkpoint& checkpoint,
                      const Cut3rLoadOptions& options = Cut3rLoadOptions());

}  // namespace nn
}  // namespace scal3r
