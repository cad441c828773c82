#include "scal3r/nn/cut3r_loader.h"

#include <string>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "scal3r/io/safetensors.h"
#include "scal3r/nn/cut3r_stream.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace nn {
namespace {

constexpr const char* kModelString =
    "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=16, pos_embed='RoPE100', rgb_head=True, "
    "pose_head=True, head_type='linear', output_mode='pts3d+pose+relative_pose', "
    "enc_embed_dim=16, enc_depth=1, enc_num_heads=2, dec_embed_dim=16, dec_depth=4, "
    "dec_num_heads=2, state_dec_num_heads=2, local_mem_size=8, patch_size=8))";

class Cut3rLoaderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::MakeTempDir("cut3r_loader");
    torch::manual_seed(5);
    model_ = Cut3rModel(Cut3rConfig::FromModelString(kModelString));
    for (const auto& item : model_->named_parameters()) {
      params_.emplace_back(item.key(), item.value().detach().contiguous());
    }
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  // Writes the model's parameters (optionally edited) as a safetensors checkpoint.
  std::filesystem::path Save(const std::string& name, const std::string& drop_prefix = "",
                             const std::string& reshape_key = "", const std::string& extra_key = "") {
    std::vector<SafetensorsEntry> entries;
    std::vector<torch::Tensor> keep;
    for (const auto& [key, tensor] : params_) {
      if (!drop_prefix.empty() && key.compare(0, drop_prefix.size(), drop_prefix) == 0) continue;
      torch::Tensor t = key == reshape_key ? tensor.flatten() : tensor;
      keep.push_back(t);
      TensorView v;
      v.shape = t.sizes().vec();
      v.strides = ContiguousStrides(v.shape);
      v.storage_data = static_cast<const uint8_t*>(t.data_ptr());
      v.storage_numel = t.numel();
      entries.push_back({key, v});
    }
    torch::Tensor extra = torch::zeros({3});
    if (!extra_key.empty()) {
      TensorView v;
      v.shape = {3};
      v.strides = {1};
      v.storage_data = static_cast<const uint8_t*>(extra.data_ptr());
      v.storage_numel = 3;
      entries.push_back({extra_key, v});
    }
    const auto path = dir_ / name;
    WriteSafetensors(path, entries, {{"model", kModelString}});
    return path;
  }

  void ExpectLoadError(const std::filesystem::path& path, const std::vector<std::string>& needles) {
    try {
      LoadCut3r(path);
      ADD_FAILURE() << "loaded " << path;
    } catch (const Error& e) {
      for (const auto& needle : needles) {
        EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      }
    }
  }

  std::filesystem::path dir_;
  Cut3rModel model_{nullptr};
  std::vector<std::pair<std::string, torch::Tensor>> params_;
};

TEST_F(Cut3rLoaderTest, RoundTripThroughSafetensorsGivesTheSameModel) {
  LoadedCut3r loaded = LoadCut3r(Save("ok.safetensors"));
  EXPECT_EQ(loaded.model_string, kModelString);
  EXPECT_TRUE(loaded.copied_keys.empty());
  const torch::Tensor image = torch::rand({1, 3, 16, 24}) * 2 - 1;
  model_->eval();
  Cut3rStream a(model_), b(loaded.model);
  const Cut3rFrameOutput oa = a.Step(image, {});
  const Cut3rFrameOutput ob = b.Step(image, {});
  EXPECT_TRUE(torch::equal(oa.head.pts3d_in_self_view, ob.head.pts3d_in_self_view));
  EXPECT_TRUE(torch::equal(oa.camera_token, ob.camera_token));
  for (const auto& p : loaded.model->parameters()) EXPECT_FALSE(p.requires_grad());
}

TEST_F(Cut3rLoaderTest, StrictChecksNameTheTensor) {
  ExpectLoadError(Save("missing.safetensors", "downstream_head.relative_pose_head."),
                  {"downstream_head.relative_pose_head.mlp.fc1.weight"});
  ExpectLoadError(Save("shape.safetensors", "", "decoder_embed.weight"),
                  {"decoder_embed.weight", "[256]", "[16, 16]"});
  ExpectLoadError(Save("extra.safetensors", "", "", "film_gamma_layers.0.weight"),
                  {"film_gamma_layers.0.weight", "does not belong"});
}

TEST_F(Cut3rLoaderTest, StateDecoderFallsBackToImageDecoder) {
  LoadedCut3r loaded = LoadCut3r(Save("dust3r_style.safetensors", "dec_blocks_state."));
  EXPECT_FALSE(loaded.copied_keys.empty());
  auto params = loaded.model->named_parameters();
  EXPECT_TRUE(torch::equal(params["dec_blocks_state.0.attn.qkv.weight"],
                           params["dec_blocks.0.attn.qkv.weight"]));
}

TEST_F(Cut3rLoaderTest, MissingModelStringIsAnError) {
  const auto path = dir_ / "nostring.safetensors";
  TensorView v;
  torch::Tensor t = torch::zeros({2});
  v.shape = {2};
  v.strides = {1};
  v.storage_data = static_cast<const uint8_t*>(t.data_ptr());
  v.storage_numel = 2;
  WriteSafetensors(path, {{"pose_token", v}}, {});
  ExpectLoadError(path, {"no model string"});
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
