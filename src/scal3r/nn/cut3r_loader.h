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

// The state dict of a checkpoint: tensors under "model/" (torch.save of {'model': ...}) or
// "state_dict/" (Lightning) or at the top level, with a "module." prefix removed when every key
// has it. Keys map to views into the file.
std::map<std::string, TensorView> StateDictOf(const Checkpoint& checkpoint);

// Copies `tensors` into `module`'s parameters. Throws scal3r::Error naming the key for a missing
// parameter, a shape mismatch (both shapes) or an unexpected file tensor. A parameter registered
// under several names (aliases) needs only one of them in the file. `ignore` lists file keys
// that may stay unused; `fallback` maps a missing parameter name to a file key to copy from.
void LoadStateDictStrict(torch::nn::Module& module, const std::map<std::string, TensorView>& tensors,
                         const std::vector<std::string>& ignore,
                         const std::map<std::string, std::string>& fallback,
                         std::vector<std::string>* copied = nullptr);

LoadedCut3r LoadCut3r(const std::filesystem::path& path,
                      const Cut3rLoadOptions& options = Cut3rLoadOptions());
LoadedCut3r LoadCut3r(const Checkpoint& checkpoint,
                      const Cut3rLoadOptions& options = Cut3rLoadOptions());

}  // namespace nn
}  // namespace scal3r
