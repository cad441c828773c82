// Building a STream3R / Scal3R-STream3R model from a checkpoint: widths and depths from the
// tensor shapes, the rest from a config file (Hub format: config.json next to the weights) or the
// full-size defaults, weights loaded strictly with the shared loader (state_dict.h).
//
// Accepted layouts (stream3r.md 1.12, the fixture README): {'state_dict', 'config'} (Scal3R's
// ".pt new format", config: use_rel_pose_prompt, num_rel_pose_tokens, max_ref_frames), a bare
// state dict, Lightning files with a "net." prefix, and safetensors.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/nn/state_dict.h"
#include "scal3r/nn/stream3r_model.h"

namespace scal3r {
namespace nn {

struct Stream3rLoadOptions {
  // JSON with the hyperparameters that shapes cannot tell (see Stream3rConfig::ApplyJson). Empty:
  // config.json next to the checkpoint when it exists, else the full-size defaults.
  std::filesystem::path config_json;
  torch::Device device = torch::kCPU;
};

struct LoadedStream3r {
  Stream3rModel model{nullptr};
  Stream3rConfig config;
  std::filesystem::path config_source;  // the JSON used, if any
};

// True when the state dict is a STream3R one (aggregator camera tokens and frame blocks).
bool IsStream3rStateDict(const std::map<std::string, TensorView>& tensors);

LoadedStream3r LoadStream3r(const std::filesystem::path& path, const Stream3rLoadOptions& options = {});
LoadedStream3r LoadStream3r(const Checkpoint& checkpoint, const Stream3rLoadOptions& options = {});

}  // namespace nn
}  // namespace scal3r
