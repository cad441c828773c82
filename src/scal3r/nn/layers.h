// Transformer building blocks of CroCo / DUSt3R / CUT3R, with submodule names equal to the Python
// attribute names so that checkpoint keys map one to one (spec: ../shared/docs/reference/cut3r.md).
#pragma once

#include <torch/torch.h>

namespace scal3r {
namespace nn {

// 2-D rotary position embedding as the compiled curope kernel computes it (cut3r.md section 3):
// for head dim D, Q = D/4 frequencies f_j = f0 / base^(j/Q) (float32); dims [0, D/2) rotate by the
// row position, [D/2, D) by the column; inside a half, element j pairs with j + Q.
struct RopeOptions {
  double base = 100.0;
  double f0 = 1.0;
  // false (default): a negative position rotates by a negative angle (kernel semantics).
  // true: tokens with a negative position stay unrotated (Scal3R's pure-PyTorch fallback).
  bool identity_for_negative = false;
};

// x: [B, H, N, D] float32 or float16; pos: [B, N, 2] int64 (row, col). Math in float32, the result
// in x's dtype.
torch::Tensor ApplyRope2d(const torch::Tensor& x, const torch::Tensor& pos, const RopeOptions& rope);

// Linear -> GELU (exact) -> Linear ("fc1", "fc2").
class MlpImpl : public torch::nn::Module {
 public:
  MlpImpl(int64_t in, int64_t hidden, int64_t out);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(Mlp);

// Self-attention with fused "qkv" and output "proj".
class AttentionImpl : public torch::nn::Module {
 public:
  // round_qk_to_half: the encoder's quirk of rounding q and k to float16 around RoPE.
  AttentionImpl(int64_t dim, int64_t num_heads, bool round_qk_to_half = false);
  // x: [B, N, C]; pos: [B, N, 2] int64 or undefined (no RoPE); rope may be null (no RoPE).
  // The last `num_excluded_keys` tokens are queries only: they are not keys/values of anyone.
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& pos, const RopeOptions* rope,
                        int64_t num_excluded_keys = 0);
  // The rows of query-only tokens xq [B, Nq, C] alone: they attend to the keys/values of x
  // [B, N, C] (the other tokens) and not to each other, as in forward() with num_excluded_keys.
  torch::Tensor ForwardQueryRows(const torch::Tensor& xq, const torch::Tensor& x, const torch::Tensor& qpos,
                                 const torch::Tensor& pos, const RopeOptions* rope);
  torch::nn::Linear qkv{nullptr}, proj{nullptr};
  int64_t num_heads;
  bool round_qk_to_half;
};
TORCH_MODULE(Attention);

// What a cross-attention can report besides its output (TTT3R's state update reads it). The
// logits are pre-softmax, (q . k) / sqrt(head dim) after RoPE, in float32, over the keys attended.
struct AttentionProbe {
  bool want_mean_logit = false;  // mean over keys [B, H, Nq], from q . mean(k): no [Nq, Nk] matrix
  bool want_logits = false;      // every logit [B, H, Nq, Nk] (tests, debugging)
  torch::Tensor mean_logit, logits;
};

// Cross-attention with "projq", "projk", "projv", "proj".
class CrossAttentionImpl : public torch::nn::Module {
 public:
  CrossAttentionImpl(int64_t dim, int64_t num_heads);
  // query: [B, Nq, C]; memory: [B, Nk, C]; positions as in Attention. The last
  // `num_excluded_keys` memory tokens are ignored. probe: what else to report (may be null).
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& memory,
                        const torch::Tensor& qpos, const torch::Tensor& kpos,
                        const RopeOptions* rope, int64_t num_excluded_keys = 0,
                        AttentionProbe* probe = nullptr);
  torch::nn::Linear projq{nullptr}, projk{nullptr}, projv{nullptr}, proj{nullptr};
  int64_t num_heads;
};
TORCH_MODULE(CrossAttention);

// Pre-norm ViT block (croco Block): x + attn(norm1 x), then x + mlp(norm2 x).
class EncoderBlockImpl : public torch::nn::Module {
 public:
  EncoderBlockImpl(int64_t dim, int64_t num_heads, int64_t mlp_hidden, bool round_qk_to_half);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& pos, const RopeOptions* rope);
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  Attention attn{nullptr};
  Mlp mlp{nullptr};
};
TORCH_MODULE(EncoderBlock);

// DUSt3R DecoderBlock: self-attention, cross-attention to the (normalised) memory, MLP.
class DecoderBlockImpl : public torch::nn::Module {
 public:
  DecoderBlockImpl(int64_t dim, int64_t num_heads, int64_t mlp_hidden);
  // x: [B, N, C] with positions xpos; y: memory [B, M, C] with ypos. num_query_only: the last
  // tokens of x that no other token of x attends to. num_excluded_memory: the last tokens of y
  // that x does not attend to. cross_probe: reports of the cross-attention (may be null).
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& y, const torch::Tensor& xpos,
                        const torch::Tensor& ypos, const RopeOptions* rope,
                        int64_t num_query_only = 0, int64_t num_excluded_memory = 0,
                        AttentionProbe* cross_probe = nullptr);
  // The query-only rows q [B, K, C] of forward(cat(x, q), y, ...) with num_query_only = K,
  // computed from the other rows x alone (which they do not change): the same values, and an
  // autograd graph over the K rows only (training).
  torch::Tensor ForwardQueryRows(const torch::Tensor& q, const torch::Tensor& x, const torch::Tensor& y,
                                 const torch::Tensor& qpos, const torch::Tensor& xpos, const torch::Tensor& ypos,
                                 const RopeOptions* rope);
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr}, norm3{nullptr}, norm_y{nullptr};
  Attention attn{nullptr};
  CrossAttention cross_attn{nullptr};
  Mlp mlp{nullptr};
};
TORCH_MODULE(DecoderBlock);

// Modulated LayerNorm: LN(x) * (1 + scale) + shift with (shift, scale) = mlp(c) ("norm", "mlp").
class ModulatedLayerNormImpl : public torch::nn::Module {
 public:
  ModulatedLayerNormImpl(int64_t dim, int64_t cond_dim);
  // x: [B, N, C]; c: [B, Cc].
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& c);
  torch::nn::LayerNorm norm{nullptr};
  torch::nn::Sequential mlp{nullptr};
};
TORCH_MODULE(ModulatedLayerNorm);

// ConditionModulationBlock of the CUT3R head ("norm1", "attn", "norm2", "mlp").
class ModulationBlockImpl : public torch::nn::Module {
 public:
  ModulationBlockImpl(int64_t dim, int64_t num_heads, int64_t mlp_hidden);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& c, const torch::Tensor& pos,
                        const RopeOptions* rope);
  ModulatedLayerNorm norm1{nullptr}, norm2{nullptr};
  Attention attn{nullptr};
  Mlp mlp{nullptr};
};
TORCH_MODULE(ModulationBlock);

// Conv2d(3 -> dim, kernel = stride = patch) as "proj".
class PatchEmbedImpl : public torch::nn::Module {
 public:
  PatchEmbedImpl(int64_t in_channels, int64_t dim, int64_t patch);
  // image: [B, Cin, H, W] -> tokens [B, N, dim], N = (H/p)(W/p) row-major.
  torch::Tensor forward(const torch::Tensor& image);
  torch::nn::Conv2d proj{nullptr};
};
TORCH_MODULE(PatchEmbed);

// Relative poses [..., 4, 4] from raw head outputs [..., 9]: t = [0:3]; rotation rows x, y, z by
// Gram-Schmidt of a = [3:6], b = [6:9]: x = a/|a|, z = (x cross b)/|x cross b|, y = z cross x.
torch::Tensor PoseFromRaw9(const torch::Tensor& raw9);

// LayerNorm options used everywhere: eps 1e-6, affine.
torch::nn::LayerNorm MakeLayerNorm(int64_t dim);

}  // namespace nn
}  // namespace scal3r
