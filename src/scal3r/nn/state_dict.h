// What every backbone loader shares: finding the state dict in a checkpoint and copying it into
// a module strictly (every parameter from the file, every file tensor used or explicitly
// ignored, shapes equal; parameters whose name starts with an `optional` prefix may be missing and
// keep their initialisation). CUT3R and STream3R loaders differ only in how they build the module.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "scal3r/io/checkpoint.h"

namespace scal3r {
namespace nn {

// The state dict of a checkpoint: tensors under "model/" (torch.save of {'model': ...}) or
// "state_dict/" (Lightning) or at the top level, with a "module." or (Lightning) "net." prefix removed when every key has it. Keys map to views into the file.
std::map<std::string, TensorView> StateDictOf(const Checkpoint& checkpoint);

// Copies `tensors` into `module`'s parameters. Throws scal3r::Error naming the key for a missing
// parameter, a shape mismatch (both shapes) or an unexpected file tensor. A parameter registered
// under several names (aliases) needs only one of them in the file. `ignore` lists file keys
// that may stay unused; `fallback` maps a missing parameter name to a file key to copy from.
void LoadStateDictStrict(torch::nn::Module& module, const std::map<std::string, TensorView>& tensors,
                         const std::vector<std::string>& ignore,
                         const std::map<std::string, std::string>& fallback,
                         std::vector<std::string>* copied = nullptr,
                         const std::vector<std::string>& optional = {});

// Tensor shapes by key.
std::map<std::string, std::vector<int64_t>> ShapesOf(const std::map<std::string, TensorView>& tensors);

}  // namespace nn
}  // namespace scal3r
