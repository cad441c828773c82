#include "scal3r/nn/precision.h"

#include <ATen/autocast_mode.h>
#include <gtest/gtest.h>

#include "scal3r/nn/backbone.h"
#include "scal3r/nn/cut3r_model.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {
namespace {

// A small random CUT3R with a DPT head, a pose head and relative-pose queries.
constexpr const char* kModelString =
    "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=32, state_pe='2d', pos_embed='RoPE100', "
    "rgb_head=True, pose_head=True, head_type='dpt', output_mode='pts3d+pose+relative_pose', "
    "enc_embed_dim=64, enc_depth=2, enc_num_heads=2, dec_embed_dim=48, dec_depth=4, "
    "dec_num_heads=3, num_prompt_tokens=1, use_mask_attention=True, state_dec_num_heads=2, "
    "local_mem_size=16))";

TEST(Precision, NamesAndTheCpuRule) {
  EXPECT_EQ(PrecisionFromString("bf16"), Precision::kBf16);
  EXPECT_STREQ(ToString(Precision::kFp16), "fp16");
  EXPECT_THROW(PrecisionFromString("int8"), Error);
  EXPECT_THROW(CheckPrecision(Precision::kFp16, torch::Device("cpu")), Error);
  EXPECT_NO_THROW(CheckPrecision(Precision::kBf16, torch::Device("cpu")));
}

TEST(Precision, AutocastScopeTurnsCpuAutocastOnAndRestoresIt) {
  ASSERT_FALSE(at::autocast::is_cpu_enabled());
  {
    const AutocastScope scope(Precision::kBf16, torch::Device("cpu"));
    EXPECT_TRUE(at::autocast::is_cpu_enabled());
    EXPECT_EQ(at::autocast::get_autocast_cpu_dtype(), at::kBFloat16);
    const torch::Tensor a = torch::randn({8, 8}), b = torch::randn({8, 8});
    EXPECT_EQ(torch::mm(a, b).scalar_type(), at::kBFloat16);
    // Layer norms run in float32 under it (libtorch's CPU kernel would throw on bfloat16 input
    // with float32 weights).
    torch::nn::LayerNorm norm(torch::nn::LayerNormOptions({8}));
    EXPECT_EQ(norm(torch::mm(a, b)).scalar_type(), at::kFloat);
  }
  EXPECT_FALSE(at::autocast::is_cpu_enabled());
  const AutocastScope none(Precision::kFp32, torch::Device("cpu"));
  EXPECT_FALSE(at::autocast::is_cpu_enabled());
}

// The same frames through fp32 and bf16: float32 outputs, close to float32's; the relative poses
// (computed in float32 from bf16 features) within a degree.
TEST(Precision, Bf16BackboneOutputsAreFloat32AndCloseToFloat32s) {
  torch::manual_seed(3);
  Cut3rModel model(Cut3rConfig::FromModelString(kModelString));
  model->eval();
  const torch::Tensor image = torch::rand({1, 3, 64, 96}) * 2 - 1;
  const torch::Tensor image2 = (image + 0.1 * torch::randn_like(image)).clamp(-1, 1);
  std::vector<BackboneFrame> out[2];
  for (int p = 0; p < 2; ++p) {
    Cut3rBackbone backbone(model);
    backbone.set_precision(p == 0 ? Precision::kFp32 : Precision::kBf16);
    torch::NoGradGuard no_grad;
    out[p].push_back(backbone.Step(image, {}, false));
    backbone.Commit();
    out[p].push_back(backbone.Step(image2, {out[p][0].camera_token}, false));
  }
  ASSERT_FALSE(at::autocast::is_cpu_enabled());
  for (size_t f = 0; f < 2; ++f) {
    const BackboneFrame &a = out[0][f], &b = out[1][f];
    for (const torch::Tensor* t : {&b.points_cam, &b.conf_cam, &b.camera_token, &b.relative_poses}) {
      EXPECT_EQ(t->scalar_type(), at::kFloat);
    }
    const torch::Tensor rel = (b.points_cam - a.points_cam).norm(2, -1) / a.points_cam.norm(2, -1).clamp_min(1e-6);
    const double median = rel.flatten().median().item<double>();
    EXPECT_GT(median, 0.0) << "bf16 computed nothing in bfloat16?";
    EXPECT_LT(median, 0.03) << "frame " << f;
    EXPECT_LT(((b.conf_cam - a.conf_cam).abs() / a.conf_cam).flatten().median().item<double>(), 0.03);
    EXPECT_LT(((b.camera_token - a.camera_token).norm() / a.camera_token.norm()).item<double>(), 0.05);
  }
  // cur_from_ref rotation angle difference.
  const torch::Tensor Ra = out[0][1].relative_poses[0][0].narrow(0, 0, 3).narrow(1, 0, 3).to(torch::kFloat64);
  const torch::Tensor Rb = out[1][1].relative_poses[0][0].narrow(0, 0, 3).narrow(1, 0, 3).to(torch::kFloat64);
  const double c = ((torch::matmul(Ra.transpose(0, 1), Rb).trace().item<double>() - 1) / 2);
  EXPECT_LT(std::acos(std::min(1.0, std::max(-1.0, c))) * 180 / M_PI, 1.0);
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
