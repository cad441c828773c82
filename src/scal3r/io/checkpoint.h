// Checkpoints as flat lists of named tensors and values, from PyTorch files (torch.save zip and
// legacy formats, Lightning .ckpt) and safetensors. Nothing in a file is executed (see pickle.h).
//
// Keys are the path from the top object down to a tensor or value, joined by '/': dict keys,
// attribute names of inert objects (argparse.Namespace, OmegaConf DictConfig content) and list
// indices, e.g. "model/blocks.0.attn.qkv.weight" or "args/model".
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "scal3r/io/mapped_file.h"
#include "scal3r/io/tensor_view.h"

namespace scal3r {

enum class CheckpointFormat { kTorchZip, kTorchLegacy, kSafetensors };
std::string ToString(CheckpointFormat format);

struct CheckpointTensor {
  std::string key;
  TensorView view;  // points into the mapped file
};

struct Checkpoint {
  CheckpointFormat format = CheckpointFormat::kTorchZip;
  std::vector<CheckpointTensor> tensors;  // in file (traversal) order
  // Every non-tensor leaf: null, booleans, numbers, strings, empty containers ({} / []), and a
  // descriptive string for inert objects with no readable content, globals, bytes and big ints.
  std::vector<std::pair<std::string, nlohmann::ordered_json>> values;
  // safetensors __metadata__ (empty for PyTorch files).
  std::vector<std::pair<std::string, std::string>> metadata;
  std::shared_ptr<const MappedFile> file;

  const CheckpointTensor* FindTensor(const std::string& key) const;
  const nlohmann::ordered_json* FindValue(const std::string& key) const;
  // The model-constructor string: value "args/model" (OmegaConf or argparse args), else
  // safetensors metadata "model".
  std::optional<std::string> ModelString() const;
};

struct CheckpointOptions {
  // Deepest nesting of containers accepted while flattening.
  int max_depth = 256;
};

// Opens `path` (memory-mapped) and reads it in the format its first bytes announce. Throws
// scal3r::Error naming the file and the problem for anything malformed: truncated archives,
// corrupt pickles, missing storage records, storages shorter than their tensors, bad
// safetensors headers.
Checkpoint LoadCheckpoint(const std::filesystem::path& path,
                          const CheckpointOptions& options = CheckpointOptions());
// The same for bytes already mapped or in memory.
Checkpoint LoadCheckpoint(std::shared_ptr<const MappedFile> file,
                          const CheckpointOptions& options = CheckpointOptions());

}  // namespace scal3r
