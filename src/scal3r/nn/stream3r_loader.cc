#include "scal3r/nn/stream3r_loader.h"

#include <fstream>

#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {

bool IsStream3rStateDict(const std::map<std::string, TensorView>& tensors) {
  return tensors.count("aggregator.camera_token") > 0 && tensors.count("aggregator.register_token") > 0;
}

LoadedStream3r LoadStream3r(const Checkpoint& checkpoint, const Stream3rLoadOptions& options) {
  const std::string name = checkpoint.file ? checkpoint.file->name() : std::string("checkpoint");
  const std::map<std::string, TensorView> tensors = StateDictOf(checkpoint);
  SCAL3R_THROW_CHECK(IsStream3rStateDict(tensors))
      << name << ": not a STream3R checkpoint (no aggregator.camera_token / aggregator.register_token)";
  LoadedStream3r loaded;
  Stream3rConfig& config = loaded.config;
  // The checkpoint's own config dict ({'state_dict', 'config'} layout).
  nlohmann::json stored = nlohmann::json::object();
  for (const auto& [key, value] : checkpoint.values) {
    if (key.rfind("config/", 0) == 0) stored[key.substr(7)] = value;
  }
  std::filesystem::path json_path = options.config_json;
  if (json_path.empty() && checkpoint.file) {
    const std::filesystem::path sibling = std::filesystem::path(checkpoint.file->name()).parent_path() / "config.json";
    if (std::filesystem::is_regular_file(sibling)) json_path = sibling;
  }
  if (!json_path.empty()) {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(ReadFileToString(json_path));
    } catch (const nlohmann::json::exception& e) {
      SCAL3R_THROW() << json_path.string() << ": not valid JSON (" << e.what() << ")";
    }
    try {
      config.ApplyJson(j);
    } catch (const Error& e) {
      SCAL3R_THROW() << json_path.string() << ": " << e.what();
    }
    loaded.config_source = json_path;
  }
  if (!stored.empty()) config.ApplyJson(stored);
  config.InferFromShapes(ShapesOf(tensors));
  try {
    config.Check();
  } catch (const Error& e) {
    SCAL3R_THROW() << name << ": " << e.what();
  }
  loaded.model = Stream3rModel(config);
  LoadStateDictStrict(*loaded.model, tensors, /*ignore=*/{}, /*fallback=*/{});
  loaded.model->to(options.device);
  loaded.model->eval();
  for (auto& p : loaded.model->parameters()) p.set_requires_grad(false);
  return loaded;
}

LoadedStream3r LoadStream3r(const std::filesystem::path& path, const Stream3rLoadOptions& options) {
  return LoadStream3r(LoadCheckpoint(path), options);
}

}  // namespace nn
}  // namespace scal3r
