// Building the full configurations (512 DPT Scal3R-CUT3R, 512 DPT CUT3R, 224 linear CUT3R) from
// their model strings alone gives exactly the reference's state-dict key -> shape lists
// ($SCAL3R_MANIFESTS, default ../shared/fixtures/manifests). No weights are needed.
#include <fstream>
#include <map>
#include <set>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/nn/cut3r_model.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace nn {
namespace {

void CheckManifest(const std::string& file) {
  const auto path = testing::DataDir("SCAL3R_MANIFESTS", "fixtures/manifests") / file;
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "manifest not found: " << path;
  std::ifstream in(path);
  const nlohmann::json manifest = nlohmann::json::parse(in);
  std::map<std::string, std::vector<int64_t>> expected;
  for (const auto& t : manifest.at("tensors")) {
    expected[t.at("key").get<std::string>()] = t.at("shape").get<std::vector<int64_t>>();
  }
  ASSERT_EQ(expected.size(), manifest.at("num_tensors").get<size_t>());

  const Cut3rConfig config = Cut3rConfig::FromModelString(manifest.at("model_string").get<std::string>());
  Cut3rModel model(config);
  std::map<std::string, std::vector<int64_t>> actual;
  for (const auto& item : model->named_parameters()) actual[item.key()] = item.value().sizes().vec();
  if (manifest.contains("buffers")) {
    EXPECT_EQ(model->named_buffers().size(), manifest.at("buffers").size());
  }

  for (const auto& [key, shape] : expected) {
    const auto it = actual.find(key);
    if (it == actual.end()) {
      ADD_FAILURE() << file << ": model lacks " << key;
    } else {
      EXPECT_EQ(it->second, shape) << file << ": " << key;
    }
  }
  for (const auto& [key, shape] : actual) {
    EXPECT_TRUE(expected.count(key) > 0) << file << ": model has extra " << key;
  }
  // Unique parameters (aliases counted once) match the reference's count.
  if (manifest.contains("num_params")) {
    int64_t unique = 0;
    std::set<const void*> seen;
    for (const auto& p : model->parameters()) {
      if (seen.insert(p.unsafeGetTensorImpl()).second) unique += p.numel();
    }
    EXPECT_EQ(unique, manifest.at("num_params").get<int64_t>()) << file;
  }
}

TEST(Cut3rManifest, Scal3rCut3r512Dpt) { CheckManifest("scal3r_cut3r_512_dpt.json"); }
TEST(Cut3rManifest, Cut3r512Dpt) { CheckManifest("cut3r_512_dpt.json"); }
TEST(Cut3rManifest, Cut3r224Linear) { CheckManifest("cut3r_224_linear.json"); }

}  // namespace
}  // namespace nn
}  // namespace scal3r
