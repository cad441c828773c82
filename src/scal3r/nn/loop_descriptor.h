// The loop-closure place descriptor of the reference: DINOv2 ViT (patch 14, class token,
// LayerScale, dinov2's position-embedding interpolation) and the SALAD aggregator (optimal
// transport of local features to clusters with a dust bin), as VGGT-Long's VPR model builds them
// (spec: scal3r-cut3r.md section 4; fixture: ../shared/fixtures/salad_tiny/README.md).
// Module names follow the checkpoint keys: "backbone.model.<dinov2 key>", "aggregator.<key>".
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/nn/layers.h"

namespace scal3r {
namespace nn {

struct Dinov2Options {
  int64_t embed_dim = 768;
  int64_t depth = 12;
  int64_t num_heads = 12;
  int64_t mlp_hidden = 3072;
  int64_t patch_size = 14;
  int64_t pos_grid = 37;  // the pretrained position grid is pos_grid x pos_grid
  double interpolate_offset = 0.1;  // 0: interpolate to the grid size exactly (explicit size)
  bool interpolate_antialias = false;
  int64_t num_register_tokens = 0;  // "register_tokens", inserted after the class token
};

class LayerScaleImpl : public torch::nn::Module {
 public:
  explicit LayerScaleImpl(int64_t dim);
  torch::Tensor forward(const torch::Tensor& x) { return x * gamma; }
  torch::Tensor gamma;
};
TORCH_MODULE(LayerScale);

class Dinov2BlockImpl : public torch::nn::Module {
 public:
  Dinov2BlockImpl(int64_t dim, int64_t num_heads, int64_t mlp_hidden);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  Attention attn{nullptr};
  LayerScale ls1{nullptr}, ls2{nullptr};
  Mlp mlp{nullptr};
};
TORCH_MODULE(Dinov2Block);

struct Dinov2Output {
  // [B, 1 + R + n, D] after the final LayerNorm: class token, R register tokens, patches.
  torch::Tensor tokens_norm;
  // Intermediates (record): patch embedding [B, n, D], block input [B, 1+n, D], the added
  // position embedding [1, 1+n, D], each block's output.
  torch::Tensor patch_embed, tokens_in, pos_embed;
  std::vector<torch::Tensor> blocks;
};

class Dinov2Impl : public torch::nn::Module {
 public:
  explicit Dinov2Impl(const Dinov2Options& options);
  // image: [B, 3, H, W] ImageNet-normalised, H and W multiples of the patch size.
  Dinov2Output forward(const torch::Tensor& image, bool record = false);
  // dinov2's interpolate_pos_encoding: the stored table for a square input of the stored grid,
  // else bicubic (A = -0.75, align_corners false, no antialias) with scale factors
  // ((gh + offset) / M, (gw + offset) / M), rows first; with offset 0 an explicit size (gh, gw)
  // and optionally antialiased (STream3R's DINOv2). -> [1, 1 + gh*gw, D]
  torch::Tensor PositionEmbedding(int64_t height, int64_t width);

  Dinov2Options options;
  torch::Tensor cls_token, pos_embed, mask_token, register_tokens;
  PatchEmbed patch_embed{nullptr};
  torch::nn::ModuleList blocks{nullptr};
  torch::nn::LayerNorm norm{nullptr};
};
TORCH_MODULE(Dinov2);

struct SaladOptions {
  int64_t num_channels = 768;
  int64_t num_clusters = 64;
  int64_t cluster_dim = 128;
  int64_t token_dim = 256;
  int64_t hidden = 512;
  int sinkhorn_iterations = 3;
};

struct SaladOutput {
  torch::Tensor descriptor;  // [B, token_dim + cluster_dim * num_clusters], unit norm
  // Intermediates: f [B, l, n], scores [B, m, n], t [B, g], log plan [B, m+1, n],
  // assignment [B, m, n], aggregated V [B, l, m] (columns normalised).
  torch::Tensor cluster_features, scores, token_features, log_plan, assignment, aggregated;
};

class SaladImpl : public torch::nn::Module {
 public:
  explicit SaladImpl(const SaladOptions& options);
  // patches: [B, D, gh, gw]; class_token: [B, D].
  SaladOutput forward(const torch::Tensor& patches, const torch::Tensor& class_token);
  SaladOptions options;
  torch::nn::Sequential token_features{nullptr}, cluster_features{nullptr}, score{nullptr};
  torch::Tensor dust_bin;
};
TORCH_MODULE(Salad);

// The backbone wrapper ("backbone.model") and the aggregator.
class DinoBackboneImpl : public torch::nn::Module {
 public:
  explicit DinoBackboneImpl(const Dinov2Options& options);
  Dinov2 model{nullptr};
};
TORCH_MODULE(DinoBackbone);

struct LoopDescriptorOutput {
  torch::Tensor descriptor;  // [B, E]
  torch::Tensor input;       // [B, 3, S, S] resized, ImageNet-normalised
  Dinov2Output backbone;
  SaladOutput salad;
};

class LoopDescriptorModelImpl : public torch::nn::Module {
 public:
  LoopDescriptorModelImpl(const Dinov2Options& backbone, const SaladOptions& aggregator);
  // image: [B, 3, H, W] in [-1, 1] (the reconstruction model's input). -> [0, 1], bilinear resize
  // to size x size (align_corners false, no antialias), ImageNet normalisation, DINOv2, SALAD.
  LoopDescriptorOutput forward(const torch::Tensor& image, int64_t size = 336, bool record = false);
  DinoBackbone backbone{nullptr};
  Salad aggregator{nullptr};
};
TORCH_MODULE(LoopDescriptorModel);

struct LoopDescriptorLoadOptions {
  // Attention heads (not stored in the weights); 0: embed_dim / 64 as in every released DINOv2.
  int64_t num_heads = 0;
  torch::Device device = torch::kCPU;
};

// Builds the model from `salad_checkpoint` (dino_salad.ckpt: a flat state dict with backbone and
// aggregator; a Lightning-style "state_dict" level is accepted too). When `backbone_checkpoint`
// (dinov2_vitb14_pretrain.pth) is given and the SALAD file lacks backbone tensors, the backbone
// comes from it. Widths from tensor shapes, strict loading (names and shapes).
LoopDescriptorModel LoadLoopDescriptorModel(const std::filesystem::path& salad_checkpoint,
                                            const std::filesystem::path& backbone_checkpoint = {},
                                            const LoopDescriptorLoadOptions& options = {});

}  // namespace nn
}  // namespace scal3r
