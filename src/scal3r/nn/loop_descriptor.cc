#include "scal3r/nn/loop_descriptor.h"

#include <cmath>

#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {
namespace {

torch::Tensor L2Normalize(const torch::Tensor& x, int64_t dim) {
  return x / x.norm(2, dim, true).clamp_min(1e-12);
}

torch::nn::Conv2d Conv1x1(int64_t in, int64_t out) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 1));
}

// SALAD's log-domain Sinkhorn with a dust-bin row (reg 1). scores: [B, m, n] -> log P [B, m+1, n].
torch::Tensor MatchingLogProbs(const torch::Tensor& scores, const torch::Tensor& dust_bin, int iterations) {
  const int64_t B = scores.size(0), m = scores.size(1), n = scores.size(2);
  SCAL3R_THROW_CHECK(n > m) << "SALAD needs more patches (" << n << ") than clusters (" << m << ")";
  const torch::Tensor M =
      torch::cat({scores, dust_bin.reshape({1, 1, 1}).expand({B, 1, n}).to(scores.dtype())}, 1);
  const auto opts = scores.options();
  // float32 constants as the reference builds them.
  const torch::Tensor norm = -torch::tensor(std::log(static_cast<double>(n + m)), opts);
  torch::Tensor log_a = norm.expand({m + 1}).contiguous();
  log_a[m] = log_a[m] + std::log(static_cast<double>(n - m));
  const torch::Tensor log_b = norm.expand({n}).contiguous();
  torch::Tensor u = torch::zeros({B, m + 1}, opts), v = torch::zeros({B, n}, opts);
  for (int k = 0; k < iterations; ++k) {
    u = log_a.unsqueeze(0) - torch::logsumexp(M + v.unsqueeze(1), 2);
    v = log_b.unsqueeze(0) - torch::logsumexp(M + u.unsqueeze(2), 1);
  }
  return M + u.unsqueeze(2) + v.unsqueeze(1) - norm;
}

}  // namespace

LayerScaleImpl::LayerScaleImpl(int64_t dim) { gamma = register_parameter("gamma", torch::ones({dim})); }

Dinov2BlockImpl::Dinov2BlockImpl(int64_t dim, int64_t num_heads, int64_t mlp_hidden) {
  norm1 = register_module("norm1", MakeLayerNorm(dim));
  attn = register_module("attn", Attention(dim, num_heads));
  ls1 = register_module("ls1", LayerScale(dim));
  norm2 = register_module("norm2", MakeLayerNorm(dim));
  mlp = register_module("mlp", Mlp(dim, mlp_hidden, dim));
  ls2 = register_module("ls2", LayerScale(dim));
}

torch::Tensor Dinov2BlockImpl::forward(const torch::Tensor& x) {
  torch::Tensor out = x + ls1(attn(norm1(x), torch::Tensor(), nullptr));
  return out + ls2(mlp(norm2(out)));
}

Dinov2Impl::Dinov2Impl(const Dinov2Options& o) : options(o) {
  const int64_t D = o.embed_dim;
  cls_token = register_parameter("cls_token", torch::zeros({1, 1, D}));
  pos_embed = register_parameter("pos_embed", torch::zeros({1, 1 + o.pos_grid * o.pos_grid, D}));
  mask_token = register_parameter("mask_token", torch::zeros({1, D}));
  if (o.num_register_tokens > 0) {
    register_tokens = register_parameter("register_tokens", torch::zeros({1, o.num_register_tokens, D}));
  }
  patch_embed = register_module("patch_embed", PatchEmbed(3, D, o.patch_size));
  blocks = register_module("blocks", torch::nn::ModuleList());
  for (int64_t k = 0; k < o.depth; ++k) blocks->push_back(Dinov2Block(D, o.num_heads, o.mlp_hidden));
  norm = register_module("norm", MakeLayerNorm(D));
}

torch::Tensor Dinov2Impl::PositionEmbedding(int64_t height, int64_t width) {
  const int64_t p = options.patch_size;
  const int64_t gh = height / p, gw = width / p;
  const int64_t N = pos_embed.size(1) - 1;
  const int64_t M = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(N))));
  SCAL3R_THROW_CHECK(M * M == N) << "DINOv2 position embedding of " << N << " entries is not a square grid";
  if (gh * gw == N && height == width) return pos_embed;
  const torch::Tensor cls = pos_embed.narrow(1, 0, 1);
  const torch::Tensor grid =
      pos_embed.narrow(1, 1, N).reshape({1, M, M, pos_embed.size(2)}).permute({0, 3, 1, 2}).to(torch::kFloat32);
  const double sy = (static_cast<double>(gh) + options.interpolate_offset) / static_cast<double>(M);
  const double sx = (static_cast<double>(gw) + options.interpolate_offset) / static_cast<double>(M);
  auto interp = torch::nn::functional::InterpolateFuncOptions().mode(torch::kBicubic).align_corners(false);
  if (options.interpolate_offset != 0.0) {
    interp.scale_factor(std::vector<double>{sy, sx}).recompute_scale_factor(false);
  } else {
    interp.size(std::vector<int64_t>{gh, gw});
  }
  if (options.interpolate_antialias) interp.antialias(true);
  torch::Tensor out = torch::nn::functional::interpolate(grid, interp);
  SCAL3R_THROW_CHECK(out.size(2) == gh && out.size(3) == gw)
      << "position embedding interpolation gave " << out.sizes() << " for a " << gh << "x" << gw << " grid";
  out = out.permute({0, 2, 3, 1}).reshape({1, gh * gw, pos_embed.size(2)}).to(pos_embed.dtype());
  return torch::cat({cls, out}, 1);
}

Dinov2Output Dinov2Impl::forward(const torch::Tensor& image, bool record) {
  Dinov2Output out;
  const int64_t B = image.size(0);
  const torch::Tensor patches = patch_embed(image);
  torch::Tensor x = torch::cat({cls_token.expand({B, 1, cls_token.size(2)}), patches}, 1);
  const torch::Tensor pe = PositionEmbedding(image.size(2), image.size(3));
  x = x + pe;
  if (register_tokens.defined()) {
    x = torch::cat({x.narrow(1, 0, 1), register_tokens.expand({B, register_tokens.size(1), register_tokens.size(2)}),
                    x.narrow(1, 1, x.size(1) - 1)}, 1);
  }
  if (record) {
    out.patch_embed = patches;
    out.tokens_in = x;
    out.pos_embed = pe;
  }
  for (const auto& block : *blocks) {
    x = block->as<Dinov2Block>()->forward(x);
    if (record) out.blocks.push_back(x);
  }
  out.tokens_norm = norm(x);
  return out;
}

SaladImpl::SaladImpl(const SaladOptions& o) : options(o) {
  token_features = register_module(
      "token_features",
      torch::nn::Sequential(torch::nn::Linear(o.num_channels, o.hidden), torch::nn::ReLU(),
                            torch::nn::Linear(o.hidden, o.token_dim)));
  cluster_features = register_module(
      "cluster_features",
      torch::nn::Sequential(Conv1x1(o.num_channels, o.hidden), torch::nn::Dropout(0.3),
                            torch::nn::ReLU(), Conv1x1(o.hidden, o.cluster_dim)));
  score = register_module(
      "score", torch::nn::Sequential(Conv1x1(o.num_channels, o.hidden), torch::nn::Dropout(0.3),
                                     torch::nn::ReLU(), Conv1x1(o.hidden, o.num_clusters)));
  dust_bin = register_parameter("dust_bin", torch::tensor(1.0));
}

SaladOutput SaladImpl::forward(const torch::Tensor& patches, const torch::Tensor& class_token) {
  SaladOutput out;
  out.cluster_features = cluster_features->forward(patches).flatten(2);  // [B, l, n]
  out.scores = score->forward(patches).flatten(2);                       // [B, m, n]
  out.token_features = token_features->forward(class_token);            // [B, g]
  out.log_plan = MatchingLogProbs(out.scores, dust_bin, options.sinkhorn_iterations);
  out.assignment = torch::exp(out.log_plan).narrow(1, 0, options.num_clusters);
  // V[c][k] = sum_j f[c][j] P[k][j]
  out.aggregated = L2Normalize(torch::matmul(out.cluster_features, out.assignment.transpose(1, 2)), 1);
  out.descriptor = L2Normalize(
      torch::cat({L2Normalize(out.token_features, -1), out.aggregated.flatten(1)}, -1), -1);
  return out;
}

DinoBackboneImpl::DinoBackboneImpl(const Dinov2Options& options) {
  model = register_module("model", Dinov2(options));
}

LoopDescriptorModelImpl::LoopDescriptorModelImpl(const Dinov2Options& b, const SaladOptions& a) {
  backbone = register_module("backbone", DinoBackbone(b));
  aggregator = register_module("aggregator", Salad(a));
}

LoopDescriptorOutput LoopDescriptorModelImpl::forward(const torch::Tensor& image, int64_t size,
                                                      bool record) {
  LoopDescriptorOutput out;
  torch::Tensor x = image * 0.5 + 0.5;
  x = torch::nn::functional::interpolate(
      x, torch::nn::functional::InterpolateFuncOptions()
             .size(std::vector<int64_t>{size, size})
             .mode(torch::kBilinear)
             .align_corners(false));
  const auto opts = x.options();
  const torch::Tensor mean = torch::tensor({0.485, 0.456, 0.406}, opts).reshape({1, 3, 1, 1});
  const torch::Tensor std = torch::tensor({0.229, 0.224, 0.225}, opts).reshape({1, 3, 1, 1});
  out.input = (x - mean) / std;
  out.backbone = backbone->model(out.input, record);
  const torch::Tensor& tokens = out.backbone.tokens_norm;
  const int64_t p = backbone->model->options.patch_size;
  const int64_t gh = size / p, gw = size / p;
  const torch::Tensor patches = tokens.narrow(1, 1, gh * gw).transpose(1, 2).reshape(
      {tokens.size(0), tokens.size(2), gh, gw});
  out.salad = aggregator(patches, tokens.select(1, 0));
  out.descriptor = out.salad.descriptor;
  return out;
}

LoopDescriptorModel LoadLoopDescriptorModel(const std::filesystem::path& salad_checkpoint,
                                            const std::filesystem::path& backbone_checkpoint,
                                            const LoopDescriptorLoadOptions& options) {
  const Checkpoint salad = LoadCheckpoint(salad_checkpoint);
  std::map<std::string, TensorView> tensors = StateDictOf(salad);
  bool has_backbone = false;
  for (const auto& [key, view] : tensors) has_backbone = has_backbone || key.rfind("backbone.model.", 0) == 0;
  std::unique_ptr<Checkpoint> pretrain;
  if (!has_backbone) {
    SCAL3R_THROW_CHECK(!backbone_checkpoint.empty())
        << salad_checkpoint.string() << " has no backbone tensors (backbone.model.*); pass the "
           "DINOv2 checkpoint as well";
    pretrain = std::make_unique<Checkpoint>(LoadCheckpoint(backbone_checkpoint));
    for (const auto& [key, view] : StateDictOf(*pretrain)) tensors["backbone.model." + key] = view;
  }
  const auto shape = [&](const std::string& key) -> const std::vector<int64_t>& {
    const auto it = tensors.find(key);
    SCAL3R_THROW_CHECK(it != tensors.end()) << salad_checkpoint.string() << ": missing tensor " << key;
    return it->second.shape;
  };
  Dinov2Options b;
  const std::string prefix = "backbone.model.";
  b.embed_dim = shape(prefix + "cls_token").back();
  b.patch_size = shape(prefix + "patch_embed.proj.weight")[2];
  const int64_t n = shape(prefix + "pos_embed")[1] - 1;
  b.pos_grid = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(n))));
  b.depth = 0;
  while (tensors.count(prefix + "blocks." + std::to_string(b.depth) + ".attn.qkv.weight")) ++b.depth;
  b.mlp_hidden = shape(prefix + "blocks.0.mlp.fc1.weight")[0];
  b.num_heads = options.num_heads > 0 ? options.num_heads : b.embed_dim / 64;
  SCAL3R_THROW_CHECK(b.num_heads > 0 && b.embed_dim % b.num_heads == 0)
      << "DINOv2 width " << b.embed_dim << " is not divisible into " << b.num_heads << " heads";
  SaladOptions a;
  a.num_channels = shape("aggregator.score.0.weight")[1];
  a.hidden = shape("aggregator.score.0.weight")[0];
  a.num_clusters = shape("aggregator.score.3.weight")[0];
  a.cluster_dim = shape("aggregator.cluster_features.3.weight")[0];
  a.token_dim = shape("aggregator.token_features.2.weight")[0];
  LoopDescriptorModel model(b, a);
  LoadStateDictStrict(*model, tensors, /*ignore=*/{}, /*fallback=*/{});
  model->eval();
  model->to(options.device);
  for (auto& p : model->parameters()) p.set_requires_grad(false);
  return model;
}

}  // namespace nn
}  // namespace scal3r
