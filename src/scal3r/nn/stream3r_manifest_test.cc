// The full-size Scal3R-STream3R built from the manifest's configuration alone has exactly the
// reference's state-dict keys and shapes ($SCAL3R_MANIFESTS, default ../shared/fixtures/manifests,
// file scal3r_stream3r.json); without the relative-pose prompt it is plain STream3R (the manifest's
// Scal3R-only keys removed, the backbone's parameter count). No weights are needed.
#include <fstream>
#include <map>
#include <set>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/nn/stream3r_model.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace nn {
namespace {

using ShapeMap = std::map<std::string, std::vector<int64_t>>;

ShapeMap ModelShapes(const Stream3rConfig& config, int64_t* num_params) {
  Stream3rModel model(config);
  ShapeMap shapes;
  *num_params = 0;
  for (const auto& item : model->named_parameters()) {
    shapes[item.key()] = item.value().sizes().vec();
    *num_params += item.value().numel();
  }
  return shapes;
}

TEST(Stream3rManifest, Scal3rStream3rFullSize) {
  const auto path = testing::DataDir("SCAL3R_MANIFESTS", "fixtures/manifests") / "scal3r_stream3r.json";
  SCAL3R_SKIP_IF_MISSING(path);
  std::ifstream in(path);
  const nlohmann::json manifest = nlohmann::json::parse(in);
  ShapeMap expected;
  for (const auto& t : manifest.at("tensors")) expected[t.at("key").get<std::string>()] = t.at("shape").get<std::vector<int64_t>>();
  ASSERT_EQ(expected.size(), manifest.at("num_tensors").get<size_t>());

  torch::NoGradGuard no_grad;
  Stream3rConfig config;
  config.ApplyJson(manifest.at("config"));
  ASSERT_TRUE(config.rel_pose);
  int64_t num_params = 0;
  const ShapeMap actual = ModelShapes(config, &num_params);
  for (const auto& [key, shape] : expected) {
    const auto it = actual.find(key);
    if (it == actual.end()) {
      ADD_FAILURE() << "model lacks " << key;
    } else {
      EXPECT_EQ(it->second, shape) << key;
    }
  }
  for (const auto& [key, shape] : actual) EXPECT_TRUE(expected.count(key) > 0) << "model has extra " << key;
  EXPECT_EQ(num_params, manifest.at("num_params").get<int64_t>());

  // The configuration inferred from the shapes alone is the same model.
  Stream3rConfig inferred;
  inferred.dpt_layers = config.dpt_layers;
  inferred.InferFromShapes(expected);
  EXPECT_EQ(inferred.embed_dim, config.embed_dim);
  EXPECT_EQ(inferred.depth, config.depth);
  EXPECT_EQ(inferred.num_heads, config.num_heads);
  EXPECT_EQ(inferred.dino_depth, config.dino_depth);
  EXPECT_EQ(inferred.mlp_hidden, config.mlp_hidden);
  EXPECT_EQ(inferred.cam_mlp_hidden, config.cam_mlp_hidden);
  EXPECT_EQ(inferred.dpt_out_channels, config.dpt_out_channels);
  EXPECT_EQ(inferred.num_rel_pose_tokens, config.num_rel_pose_tokens);
  EXPECT_TRUE(inferred.rel_pose);

  // Plain STream3R: the Scal3R-only keys are the difference.
  config.rel_pose = false;
  int64_t backbone_params = 0;
  const ShapeMap plain = ModelShapes(config, &backbone_params);
  std::set<std::string> scal3r_only(manifest.at("scal3r_only_keys").begin(), manifest.at("scal3r_only_keys").end());
  for (const auto& [key, shape] : expected) EXPECT_EQ(plain.count(key) > 0, scal3r_only.count(key) == 0) << key;
  EXPECT_EQ(plain.size() + scal3r_only.size(), expected.size());
  EXPECT_EQ(backbone_params, manifest.at("summary").at("stream3r_backbone").get<int64_t>());
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
