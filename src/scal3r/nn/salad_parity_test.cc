// Parity of the loop-closure descriptor (DINOv2 + SALAD) with the reference on
// $SCAL3R_SALAD_FIXTURE (default ../shared/fixtures/salad_tiny): every recorded intermediate of
// image 0 and the descriptors and similarities of all images, for every descriptor input size
// (case) in config.json. The attention head count comes from config.json (it is not in the
// weights); tolerances are the fixture README's.
#include <fstream>
#include <map>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/nn/loop_descriptor.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace nn {
namespace {

std::filesystem::path FixtureDir() { return testing::DataDir("SCAL3R_SALAD_FIXTURE", "fixtures/salad_tiny"); }

void ExpectClose(const torch::Tensor& a, const torch::Tensor& b, double tol, const std::string& what) {
  ASSERT_TRUE(a.defined()) << what;
  ASSERT_EQ(a.sizes(), b.sizes()) << what;
  EXPECT_LE((a - b).abs().max().item<double>(), tol) << what;
}

TEST(SaladParity, DescriptorsAndIntermediatesMatch) {
  const auto dir = FixtureDir();
  SCAL3R_SKIP_IF_MISSING(dir / "dino_salad.ckpt");
  std::ifstream in(dir / "config.json");
  const nlohmann::json config = nlohmann::json::parse(in);
  torch::set_num_threads(2);
  LoopDescriptorLoadOptions options;
  options.num_heads = config.at("backbone").at("num_heads").get<int64_t>();
  LoopDescriptorModel model = LoadLoopDescriptorModel(dir / "dino_salad.ckpt", dir / "backbone.pth", options);
  const auto inputs = LoadTensorMap(dir / "inputs.pth");
  const auto outputs = LoadTensorMap(dir / "outputs.pth");
  std::vector<torch::Tensor> images;
  for (int k = 0; inputs.count("images/" + std::to_string(k)); ++k) images.push_back(inputs.at("images/" + std::to_string(k)));
  ASSERT_GE(images.size(), 2u);

  constexpr double kDescriptorTol = 1e-5, kIntermediateTol = 1e-4;
  c10::InferenceMode guard;
  int checked = 0;
  for (const auto& [name, c] : config.at("cases").items()) {
    SCOPED_TRACE("case " + name);
    const int64_t size = c.at("size").get<int64_t>();
    std::vector<torch::Tensor> descriptors;
    for (size_t i = 0; i < images.size(); ++i) {
      const LoopDescriptorOutput out = model(images[i], size, /*record=*/i == 0);
      descriptors.push_back(out.descriptor.squeeze(0));
      if (i != 0) continue;
      const auto check = [&](const std::string& key, const torch::Tensor& ours, double tol) {
        ASSERT_TRUE(inputs.count(name + "." + key)) << "fixture lacks " << name << "." << key;
        ExpectClose(ours, inputs.at(name + "." + key), tol, name + "." + key);
        ++checked;
      };
      const Dinov2Output& b = out.backbone;
      const int64_t p = config.at("backbone").at("patch_size").get<int64_t>();
      check("input_resized_normalized", out.input, kIntermediateTol);
      check("patch_embed", b.patch_embed, kIntermediateTol);
      check("tokens_in", b.tokens_in, kIntermediateTol);
      check("pos_embed_interp", b.pos_embed, kIntermediateTol);
      for (size_t k = 0; k < b.blocks.size(); ++k) check("block" + std::to_string(k) + "_out", b.blocks[k], kIntermediateTol);
      check("tokens_norm", b.tokens_norm, kIntermediateTol);
      const int64_t g = size / p;
      check("patch_tokens", b.tokens_norm.narrow(1, 1, g * g).transpose(1, 2).reshape({1, -1, g, g}), kIntermediateTol);
      check("class_token", b.tokens_norm.select(1, 0), kIntermediateTol);
      check("cluster_features", out.salad.cluster_features, kIntermediateTol);
      check("scores", out.salad.scores, kIntermediateTol);
      check("token_features", out.salad.token_features, kIntermediateTol);
      check("sinkhorn_log_probs", out.salad.log_plan, kIntermediateTol);
      check("assignment", out.salad.assignment, kDescriptorTol);
      check("cluster_aggregated", out.salad.aggregated, kDescriptorTol);
      check("descriptor", out.descriptor, kDescriptorTol);
    }
    const torch::Tensor all = torch::stack(descriptors);
    ExpectClose(all, outputs.at(name + ".descriptors"), kDescriptorTol, name + ".descriptors");
    ExpectClose(torch::matmul(all, all.t()), outputs.at(name + ".similarity"), kDescriptorTol, name + ".similarity");
  }
  EXPECT_GT(checked, 0);
  // The row/column order of the interpolation rule, on a non-square grid.
  if (inputs.count("pos_embed_interp.nonsquare")) {
    const auto& check = config.at("nonsquare_pos_embed_check");
    const auto hw = check.at("input_hw").get<std::vector<int64_t>>();
    ExpectClose(model->backbone->model->PositionEmbedding(hw[0], hw[1]),
                inputs.at("pos_embed_interp.nonsquare"), kIntermediateTol, "pos_embed_interp.nonsquare");
  }
}

TEST(SaladParity, FullSizeModulesMatchManifests) {
  const auto dir = testing::DataDir("SCAL3R_MANIFESTS", "fixtures/manifests");
  SCAL3R_SKIP_IF_MISSING(dir / "salad_vitb14.json");
  for (const char* file : {"salad_vitb14.json", "dinov2_vitb14.json"}) {
    std::ifstream in(dir / file);
    const nlohmann::json manifest = nlohmann::json::parse(in);
    LoopDescriptorModel model{Dinov2Options(), SaladOptions()};  // ViT-B/14 + SALAD defaults
    std::map<std::string, std::vector<int64_t>> actual;
    const std::string prefix = std::string(file) == "dinov2_vitb14.json" ? "backbone.model." : "";
    for (const auto& item : model->named_parameters()) {
      if (item.key().rfind(prefix, 0) != 0) continue;
      actual[item.key().substr(prefix.size())] = item.value().sizes().vec();
    }
    std::map<std::string, std::vector<int64_t>> expected;
    for (const auto& t : manifest.at("tensors")) expected[t.at("key").get<std::string>()] = t.at("shape").get<std::vector<int64_t>>();
    EXPECT_EQ(actual, expected) << file;
  }
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
