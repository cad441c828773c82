// The tiny DINOv2 + SALAD fixture (salad_tiny, $SCAL3R_SALAD_FIXTURE) as pipeline tests use it for
// loop closure: the model, and the settings the pipeline needs from config.json (the attention
// head count, which the checkpoint does not hold; the descriptor length; the input size).
#pragma once

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "scal3r/nn/loop_descriptor.h"
#include "scal3r/pipeline/online_pipeline.h"

namespace scal3r {
namespace testing {

// Loads the fixture in `dir` and turns loop closure on in `options` with its descriptor length and
// input size (the candidate rules are the caller's).
inline nn::LoopDescriptorModel LoadSaladFixture(const std::filesystem::path& dir, OnlinePipelineOptions* options) {
  std::ifstream in(dir / "config.json");
  const nlohmann::json config = nlohmann::json::parse(in);
  nn::LoopDescriptorLoadOptions lo;
  lo.num_heads = config.at("backbone").at("num_heads").get<int64_t>();
  options->enable_loop_closure = true;
  options->loop.index.dimension = config.at("aggregator").at("descriptor_dim").get<int64_t>();
  options->descriptor_size = config.at("backbone").at("img_size").get<int>();
  return nn::LoadLoopDescriptorModel(dir / "dino_salad.ckpt", dir / "backbone.pth", lo);
}

}  // namespace testing
}  // namespace scal3r
