#include "scal3r/nn/cut3r_loader.h"

#include <set>
#include <unordered_map>

#include "scal3r/nn/torch_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace nn {
LoadedCut3r LoadCut3r(const Checkpoint& checkpoint, const Cut3rLoadOptions& options) {
  LoadedCut3r loaded;
  if (!options.model_string.empty()) {
    loaded.model_string = options.model_string;
  } else {
    const auto model = checkpoint.ModelString();
    SCAL3R_THROW_CHECK(model.has_value())
        << (checkpoint.file ? checkpoint.file->name() : std::string("checkpoint"))
        << ": no model string (args/model or metadata 'model'); pass one explicitly";
    loaded.model_string = *model;
  }
  const std::map<std::string, TensorView> tensors = StateDictOf(checkpoint);
  SCAL3R_THROW_CHECK(!tensors.empty()) << "checkpoint holds no tensors";
  std::map<std::string, std::vector<int64_t>> shapes;
  for (const auto& [key, view] : tensors) shapes[key] = view.shape;

  loaded.config = Cut3rConfig::FromModelString(loaded.model_string);
  loaded.config.InferFromShapes(shapes);
  loaded.model = Cut3rModel(loaded.config);

  // Reference load rule: without dec_blocks_state.* in the file, they start as dec_blocks.*.
  std::map<std::string, std::string> fallback;
  bool has_state_blocks = false;
  for (const auto& [key, view] : tensors) has_state_blocks = has_state_blocks || StartsWith(key, "dec_blocks_state.");
  if (!has_state_blocks) {
    for (const auto& [key, view] : tensors) {
      if (StartsWith(key, "dec_blocks.")) fallback["dec_blocks_state." + key.substr(11)] = key;
    }
  }
  std::vector<std::string> optional;
  const bool init_relative_pose = options.allow_missing_relative_pose && loaded.config.relative_pose &&
                                  tensors.count("relative_pose_token") == 0;
  if (init_relative_pose) optional = {"relative_pose_token", "prev_pose_proj.", "downstream_head.relative_pose_head."};
  LoadStateDictStrict(*loaded.model, tensors, /*ignore=*/{}, fallback, &loaded.copied_keys, optional);
  if (init_relative_pose) {
    torch::NoGradGuard no_grad;
    loaded.model->relative_pose_token.copy_(torch::randn(loaded.model->relative_pose_token.sizes()) * 0.02);
    loaded.initialised_relative_pose = true;
  }
  loaded.model->SetRopeIdentityForNegative(options.rope_identity_for_negative);
  loaded.model->to(options.device);
  loaded.model->eval();
  for (auto& p : loaded.model->parameters()) p.set_requires_grad(false);
  return loaded;
}

LoadedCut3r LoadCut3r(const std::filesystem::path& path, const Cut3rLoadOptions& options) {
  return LoadCut3r(LoadCheckpoint(path), options);
}

}  // namespace nn
}  // namespace scal3r
