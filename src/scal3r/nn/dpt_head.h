// The DPT output adapter of CroCo/DUSt3R with the dust3r forward (cut3r.md 2.8.1). Widths come
// from options (read from checkpoint shapes), not constants.
#pragma once

#include <vector>

#include <torch/torch.h>

namespace scal3r {
namespace nn {

struct DptOptions {
  std::vector<int64_t> hook_dims = {1024, 768, 768, 768};  // channels of the 4 input token sets
  std::vector<int64_t> layer_dims = {96, 192, 384, 768};
  int64_t feature_dim = 256;
  int64_t head_dim = 128;  // head.0 output (feature_dim / 2 in the reference)
  int64_t last_dim = 128;
  int64_t out_channels = 4;
  int64_t patch_size = 16;
};

// y = conv2(relu(conv1(relu(x)))) + x.
class ResidualConvUnitImpl : public torch::nn::Module {
 public:
  explicit ResidualConvUnitImpl(int64_t features);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
};
TORCH_MODULE(ResidualConvUnit);

// out_conv(up2(rcu2(x0 [+ rcu1(x1)]))).
class FeatureFusionBlockImpl : public torch::nn::Module {
 public:
  explicit FeatureFusionBlockImpl(int64_t features);
  torch::Tensor forward(const torch::Tensor& x0, const torch::Tensor& x1 = torch::Tensor());
  torch::nn::Conv2d out_conv{nullptr};
  ResidualConvUnit resConfUnit1{nullptr}, resConfUnit2{nullptr};
};
TORCH_MODULE(FeatureFusionBlock);

class DptScratchImpl : public torch::nn::Module {
 public:
  explicit DptScratchImpl(const DptOptions& options);
  torch::nn::Conv2d layer1_rn{nullptr}, layer2_rn{nullptr}, layer3_rn{nullptr}, layer4_rn{nullptr};
  FeatureFusionBlock refinenet1{nullptr}, refinenet2{nullptr}, refinenet3{nullptr},
      refinenet4{nullptr};
};
TORCH_MODULE(DptScratch);

class DptAdapterImpl : public torch::nn::Module {
 public:
  explicit DptAdapterImpl(const DptOptions& options);
  // hooks: 4 token sets [B, N, C_i] on the (H/p) x (W/p) grid -> [B, out_channels, H, W].
  torch::Tensor forward(const std::vector<torch::Tensor>& hooks, int64_t height, int64_t width);
  DptOptions options;
  torch::nn::ModuleList act_postprocess{nullptr};
  DptScratch scratch{nullptr};
  torch::nn::Sequential head{nullptr};
};
TORCH_MODULE(DptAdapter);

// x2 bilinear upsampling with align_corners = true (exactly twice the size).
torch::Tensor Upsample2x(const torch::Tensor& x);

}  // namespace nn
}  // namespace scal3r
