#include "scal3r/nn/dpt_head.h"

#include <ATen/autocast_mode.h>

namespace scal3r {
namespace nn {
namespace {

torch::nn::Conv2d Conv3x3(int64_t in, int64_t out, bool bias = true) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 3).padding(1).bias(bias));
}

torch::nn::Conv2d Conv1x1(int64_t in, int64_t out) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 1));
}

}  // namespace

torch::Tensor Upsample2x(const torch::Tensor& x) {
  return torch::nn::functional::interpolate(
      x, torch::nn::functional::InterpolateFuncOptions()
             .size(std::vector<int64_t>{2 * x.size(2), 2 * x.size(3)})
             .mode(torch::kBilinear)
             .align_corners(true));
}

ResidualConvUnitImpl::ResidualConvUnitImpl(int64_t features) {
  conv1 = register_module("conv1", Conv3x3(features, features));
  conv2 = register_module("conv2", Conv3x3(features, features));
}

torch::Tensor ResidualConvUnitImpl::forward(const torch::Tensor& x) {
  return conv2(torch::relu(conv1(torch::relu(x)))) + x;
}

FeatureFusionBlockImpl::FeatureFusionBlockImpl(int64_t features) {
  out_conv = register_module("out_conv", Conv1x1(features, features));
  resConfUnit1 = register_module("resConfUnit1", ResidualConvUnit(features));
  resConfUnit2 = register_module("resConfUnit2", ResidualConvUnit(features));
}

torch::Tensor FeatureFusionBlockImpl::forward(const torch::Tensor& x0, const torch::Tensor& x1) {
  torch::Tensor out = x0;
  if (x1.defined()) out = out + resConfUnit1(x1);
  return out_conv(Upsample2x(resConfUnit2(out)));
}

DptScratchImpl::DptScratchImpl(const DptOptions& o) {
  const auto& L = o.layer_dims;
  layer1_rn = register_module("layer1_rn", Conv3x3(L[0], o.feature_dim, false));
  layer2_rn = register_module("layer2_rn", Conv3x3(L[1], o.feature_dim, false));
  layer3_rn = register_module("layer3_rn", Conv3x3(L[2], o.feature_dim, false));
  layer4_rn = register_module("layer4_rn", Conv3x3(L[3], o.feature_dim, false));
  // The reference registers the same four convolutions a second time as a list; state_dict()
  // carries both names (scratch.layer_rn.{0..3}).
  torch::nn::ModuleList alias;
  alias->push_back(layer1_rn);
  alias->push_back(layer2_rn);
  alias->push_back(layer3_rn);
  alias->push_back(layer4_rn);
  register_module("layer_rn", alias);
  refinenet1 = register_module("refinenet1", FeatureFusionBlock(o.feature_dim));
  refinenet2 = register_module("refinenet2", FeatureFusionBlock(o.feature_dim));
  refinenet3 = register_module("refinenet3", FeatureFusionBlock(o.feature_dim));
  refinenet4 = register_module("refinenet4", FeatureFusionBlock(o.feature_dim));
}

DptAdapterImpl::DptAdapterImpl(const DptOptions& o) : options(o) {
  const auto& L = o.layer_dims;
  const auto& C = o.hook_dims;
  act_postprocess = register_module("act_postprocess", torch::nn::ModuleList());
  act_postprocess->push_back(torch::nn::Sequential(
      Conv1x1(C[0], L[0]),
      torch::nn::ConvTranspose2d(torch::nn::ConvTranspose2dOptions(L[0], L[0], 4).stride(4))));
  act_postprocess->push_back(torch::nn::Sequential(
      Conv1x1(C[1], L[1]),
      torch::nn::ConvTranspose2d(torch::nn::ConvTranspose2dOptions(L[1], L[1], 2).stride(2))));
  act_postprocess->push_back(torch::nn::Sequential(Conv1x1(C[2], L[2])));
  act_postprocess->push_back(torch::nn::Sequential(
      Conv1x1(C[3], L[3]),
      torch::nn::Conv2d(torch::nn::Conv2dOptions(L[3], L[3], 3).stride(2).padding(1))));
  scratch = register_module("scratch", DptScratch(o));
  head = register_module(
      "head", torch::nn::Sequential(
                  Conv3x3(o.feature_dim, o.head_dim),
                  torch::nn::Functional([](const torch::Tensor& x) { return Upsample2x(x); }),
                  Conv3x3(o.head_dim, o.last_dim), torch::nn::Functional([](const torch::Tensor& x) { return torch::relu(x); }),
                  torch::nn::Conv2d(torch::nn::Conv2dOptions(o.last_dim, o.out_channels, 1))));
}

torch::Tensor DptAdapterImpl::forward(const std::vector<torch::Tensor>& hooks, int64_t height,
                                      int64_t width) {
  const int64_t gh = height / options.patch_size;
  const int64_t gw = width / options.patch_size;
  std::vector<torch::Tensor> layers;
  torch::nn::Conv2d rn[4] = {scratch->layer1_rn, scratch->layer2_rn, scratch->layer3_rn,
                                   scratch->layer4_rn};
  for (size_t i = 0; i < 4; ++i) {
    const torch::Tensor& tokens = hooks[i];  // [B, N, C]
    torch::Tensor grid = tokens.transpose(1, 2).reshape({tokens.size(0), tokens.size(2), gh, gw});
    // Under CPU autocast the convolutions are oneDNN's, whose native layout is channels-last.
    if (at::autocast::is_cpu_enabled()) grid = grid.contiguous(at::MemoryFormat::ChannelsLast);
    grid = act_postprocess[i]->as<torch::nn::Sequential>()->forward(grid);
    layers.push_back(rn[i](grid));
  }
  torch::Tensor path4 = scratch->refinenet4(layers[3]);
  path4 = path4.narrow(2, 0, layers[2].size(2)).narrow(3, 0, layers[2].size(3));
  const torch::Tensor path3 = scratch->refinenet3(path4, layers[2]);
  const torch::Tensor path2 = scratch->refinenet2(path3, layers[1]);
  const torch::Tensor path1 = scratch->refinenet1(path2, layers[0]);
  return head->forward(path1);
}

}  // namespace nn
}  // namespace scal3r
