#include "scal3r/nn/layers.h"

#include <cmath>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {
namespace {

// softmax(q k^T * scale) v on [B, H, N, D] tensors.
torch::Tensor ScaledDotProductAttention(const torch::Tensor& q, const torch::Tensor& k,
                                        const torch::Tensor& v) {
  const double scale = 1.0 / std::sqrt(static_cast<double>(q.size(-1)));
  const torch::Tensor attn = torch::softmax(torch::matmul(q, k.transpose(-2, -1)) * scale, -1);
  return torch::matmul(attn, v);
}

// [B, N, C] -> [B, H, N, C/H]
torch::Tensor SplitHeads(const torch::Tensor& x, int64_t num_heads) {
  return x.reshape({x.size(0), x.size(1), num_heads, x.size(2) / num_heads}).permute({0, 2, 1, 3});
}

// [B, H, N, D] -> [B, N, H*D]
torch::Tensor MergeHeads(const torch::Tensor& x) {
  return x.permute({0, 2, 1, 3}).reshape({x.size(0), x.size(2), x.size(1) * x.size(3)});
}

}  // namespace

torch::nn::LayerNorm MakeLayerNorm(int64_t dim) {
  return torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim}).eps(1e-6));
}

torch::Tensor ApplyRope2d(const torch::Tensor& x, const torch::Tensor& pos, const RopeOptions& rope) {
  const int64_t D = x.size(-1);
  TORCH_CHECK(D % 4 == 0, "RoPE2D needs a head dim divisible by 4, got ", D);
  const int64_t Q = D / 4;
  const auto opts = torch::TensorOptions().dtype(torch::kFloat32).device(x.device());
  const torch::Tensor j = torch::arange(Q, opts);
  torch::Tensor inv_freq = torch::pow(rope.base, j / static_cast<double>(Q)).reciprocal();
  if (rope.f0 != 1.0) inv_freq = inv_freq * rope.f0;
  const torch::Tensor posf = pos.to(torch::kFloat32);  // [B, N, 2]
  const torch::Tensor xf = x.to(torch::kFloat32);      // [B, H, N, D]
  std::vector<torch::Tensor> parts;
  parts.reserve(4);
  for (int64_t half = 0; half < 2; ++half) {
    // angle: [B, 1, N, Q]
    const torch::Tensor p = posf.select(-1, half).unsqueeze(-1);
    const torch::Tensor angle = (p * inv_freq).unsqueeze(1);
    torch::Tensor cos = torch::cos(angle);
    torch::Tensor sin = torch::sin(angle);
    if (rope.identity_for_negative) {
      const torch::Tensor negative = (p < 0).unsqueeze(1);
      cos = torch::where(negative, torch::ones_like(cos), cos);
      sin = torch::where(negative, torch::zeros_like(sin), sin);
    }
    const int64_t offset = half * (D / 2);
    const torch::Tensor u = xf.narrow(-1, offset, Q);
    const torch::Tensor v = xf.narrow(-1, offset + Q, Q);
    parts.push_back(u * cos - v * sin);
    parts.push_back(v * cos + u * sin);
  }
  return torch::cat(parts, -1).to(x.scalar_type());
}

MlpImpl::MlpImpl(int64_t in, int64_t hidden, int64_t out) {
  fc1 = register_module("fc1", torch::nn::Linear(in, hidden));
  fc2 = register_module("fc2", torch::nn::Linear(hidden, out));
}

torch::Tensor MlpImpl::forward(const torch::Tensor& x) { return fc2(torch::gelu(fc1(x))); }

AttentionImpl::AttentionImpl(int64_t dim, int64_t heads, bool round)
    : num_heads(heads), round_qk_to_half(round) {
  qkv = register_module("qkv", torch::nn::Linear(dim, 3 * dim));
  proj = register_module("proj", torch::nn::Linear(dim, dim));
}

torch::Tensor AttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& pos,
                                     const RopeOptions* rope, int64_t num_excluded_keys) {
  const int64_t B = x.size(0), N = x.size(1), C = x.size(2);
  // [B, N, 3, H, D] -> [3, B, H, N, D]: q = first C outputs, k next, v last.
  const torch::Tensor qkv_out =
      qkv(x).reshape({B, N, 3, num_heads, C / num_heads}).permute({2, 0, 3, 1, 4});
  torch::Tensor q = qkv_out[0], k = qkv_out[1], v = qkv_out[2];
  if (rope != nullptr && pos.defined()) {
    if (round_qk_to_half) {
      q = ApplyRope2d(q.to(torch::kFloat16), pos, *rope).to(torch::kFloat32);
      k = ApplyRope2d(k.to(torch::kFloat16), pos, *rope).to(torch::kFloat32);
    } else {
      q = ApplyRope2d(q, pos, *rope);
      k = ApplyRope2d(k, pos, *rope);
    }
  }
  if (num_excluded_keys > 0) {
    k = k.narrow(2, 0, N - num_excluded_keys);
    v = v.narrow(2, 0, N - num_excluded_keys);
  }
  return proj(MergeHeads(ScaledDotProductAttention(q, k, v)));
}

torch::Tensor AttentionImpl::ForwardQueryRows(const torch::Tensor& xq, const torch::Tensor& x,
                                              const torch::Tensor& qpos, const torch::Tensor& pos,
                                              const RopeOptions* rope) {
  const int64_t B = x.size(0), N = x.size(1), C = x.size(2), Nq = xq.size(1);
  const int64_t D = C / num_heads;
  const torch::Tensor q_out = qkv(xq).reshape({B, Nq, 3, num_heads, D}).permute({2, 0, 3, 1, 4});
  const torch::Tensor kv_out = qkv(x).reshape({B, N, 3, num_heads, D}).permute({2, 0, 3, 1, 4});
  torch::Tensor q = q_out[0], k = kv_out[1], v = kv_out[2];
  if (rope != nullptr && pos.defined()) {
    SCAL3R_CHECK(!round_qk_to_half) << "query rows of the fp16-rounding encoder attention";
    q = ApplyRope2d(q, qpos, *rope);
    k = ApplyRope2d(k, pos, *rope);
  }
  return proj(MergeHeads(ScaledDotProductAttention(q, k, v)));
}

CrossAttentionImpl::CrossAttentionImpl(int64_t dim, int64_t heads) : num_heads(heads) {
  projq = register_module("projq", torch::nn::Linear(dim, dim));
  projk = register_module("projk", torch::nn::Linear(dim, dim));
  projv = register_module("projv", torch::nn::Linear(dim, dim));
  proj = register_module("proj", torch::nn::Linear(dim, dim));
}

torch::Tensor CrossAttentionImpl::forward(const torch::Tensor& query, const torch::Tensor& memory,
                                          const torch::Tensor& qpos, const torch::Tensor& kpos,
                                          const RopeOptions* rope, int64_t num_excluded_keys,
                                          AttentionProbe* probe) {
  torch::Tensor mem = memory;
  torch::Tensor mpos = kpos;
  if (num_excluded_keys > 0) {
    const int64_t keep = memory.size(1) - num_excluded_keys;
    mem = memory.narrow(1, 0, keep);
    if (mpos.defined()) mpos = kpos.narrow(1, 0, keep);
  }
  torch::Tensor q = SplitHeads(projq(query), num_heads);
  torch::Tensor k = SplitHeads(projk(mem), num_heads);
  const torch::Tensor v = SplitHeads(projv(mem), num_heads);
  if (rope != nullptr && qpos.defined() && mpos.defined()) {
    q = ApplyRope2d(q, qpos, *rope);
    k = ApplyRope2d(k, mpos, *rope);
  }
  if (probe != nullptr && (probe->want_mean_logit || probe->want_logits)) {
    const double scale = 1.0 / std::sqrt(static_cast<double>(q.size(-1)));
    const torch::Tensor qf = q.to(torch::kFloat32), kf = k.to(torch::kFloat32);
    if (probe->want_mean_logit) {
      // The logit is linear in k: mean_j (q . k_j) = q . mean_j k_j.
      probe->mean_logit = torch::matmul(qf, kf.mean(-2, true).transpose(-2, -1)).squeeze(-1) * scale;
    }
    if (probe->want_logits) probe->logits = torch::matmul(qf, kf.transpose(-2, -1)) * scale;
  }
  return proj(MergeHeads(ScaledDotProductAttention(q, k, v)));
}

EncoderBlockImpl::EncoderBlockImpl(int64_t dim, int64_t num_heads, int64_t mlp_hidden,
                                   bool round_qk_to_half) {
  norm1 = register_module("norm1", MakeLayerNorm(dim));
  attn = register_module("attn", Attention(dim, num_heads, round_qk_to_half));
  norm2 = register_module("norm2", MakeLayerNorm(dim));
  mlp = register_module("mlp", Mlp(dim, mlp_hidden, dim));
}

torch::Tensor EncoderBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& pos,
                                        const RopeOptions* rope) {
  torch::Tensor out = x + attn(norm1(x), pos, rope);
  return out + mlp(norm2(out));
}

DecoderBlockImpl::DecoderBlockImpl(int64_t dim, int64_t num_heads, int64_t mlp_hidden) {
  norm1 = register_module("norm1", MakeLayerNorm(dim));
  attn = register_module("attn", Attention(dim, num_heads));
  cross_attn = register_module("cross_attn", CrossAttention(dim, num_heads));
  norm2 = register_module("norm2", MakeLayerNorm(dim));
  norm3 = register_module("norm3", MakeLayerNorm(dim));
  mlp = register_module("mlp", Mlp(dim, mlp_hidden, dim));
  norm_y = register_module("norm_y", MakeLayerNorm(dim));
}

torch::Tensor DecoderBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& y,
                                        const torch::Tensor& xpos, const torch::Tensor& ypos,
                                        const RopeOptions* rope, int64_t num_query_only,
                                        int64_t num_excluded_memory, AttentionProbe* cross_probe) {
  torch::Tensor out = x + attn(norm1(x), xpos, rope, num_query_only);
  const torch::Tensor y_normed = norm_y(y);
  out = out + cross_attn->forward(norm2(out), y_normed, xpos, ypos, rope, num_excluded_memory, cross_probe);
  return out + mlp(norm3(out));
}

torch::Tensor DecoderBlockImpl::ForwardQueryRows(const torch::Tensor& q, const torch::Tensor& x,
                                                 const torch::Tensor& y, const torch::Tensor& qpos,
                                                 const torch::Tensor& xpos, const torch::Tensor& ypos,
                                                 const RopeOptions* rope) {
  torch::Tensor out = q + attn->ForwardQueryRows(norm1(q), norm1(x), qpos, xpos, rope);
  out = out + cross_attn(norm2(out), norm_y(y), qpos, ypos, rope, 0);
  return out + mlp(norm3(out));
}

ModulatedLayerNormImpl::ModulatedLayerNormImpl(int64_t dim, int64_t cond_dim) {
  norm = register_module("norm", MakeLayerNorm(dim));
  mlp = register_module("mlp", torch::nn::Sequential(torch::nn::SiLU(),
                                                     torch::nn::Linear(cond_dim, 2 * dim)));
}

torch::Tensor ModulatedLayerNormImpl::forward(const torch::Tensor& x, const torch::Tensor& c) {
  const std::vector<torch::Tensor> shift_scale = mlp->forward(c).chunk(2, -1);
  return norm(x) * (1 + shift_scale[1].unsqueeze(1)) + shift_scale[0].unsqueeze(1);
}

ModulationBlockImpl::ModulationBlockImpl(int64_t dim, int64_t num_heads, int64_t mlp_hidden) {
  norm1 = register_module("norm1", ModulatedLayerNorm(dim, dim));
  attn = register_module("attn", Attention(dim, num_heads));
  norm2 = register_module("norm2", ModulatedLayerNorm(dim, dim));
  mlp = register_module("mlp", Mlp(dim, mlp_hidden, dim));
}

torch::Tensor ModulationBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& c,
                                           const torch::Tensor& pos, const RopeOptions* rope) {
  torch::Tensor out = x + attn(norm1(x, c), pos, rope);
  return out + mlp(norm2(out, c));
}

PatchEmbedImpl::PatchEmbedImpl(int64_t in_channels, int64_t dim, int64_t patch) {
  proj = register_module(
      "proj", torch::nn::Conv2d(torch::nn::Conv2dOptions(in_channels, dim, patch).stride(patch)));
}

torch::Tensor PatchEmbedImpl::forward(const torch::Tensor& image) {
  return proj(image).flatten(2).transpose(1, 2);
}

torch::Tensor PoseFromRaw9(const torch::Tensor& raw9) {
  const torch::Tensor t = raw9.narrow(-1, 0, 3);
  const torch::Tensor a = raw9.narrow(-1, 3, 3);
  const torch::Tensor b = raw9.narrow(-1, 6, 3);
  const torch::Tensor x = a / a.norm(2, -1, true).clamp_min(1e-12);
  torch::Tensor z = torch::cross(x, b, -1);
  z = z / z.norm(2, -1, true).clamp_min(1e-12);
  const torch::Tensor y = torch::cross(z, x, -1);
  const torch::Tensor R = torch::stack({x, y, z}, -2);  // rows x, y, z
  std::vector<int64_t> shape(raw9.sizes().begin(), raw9.sizes().end() - 1);
  shape.push_back(4);
  shape.push_back(4);
  torch::Tensor T = torch::zeros(shape, raw9.options());
  T.narrow(-2, 0, 3).narrow(-1, 0, 3).copy_(R);
  T.narrow(-2, 0, 3).select(-1, 3).copy_(t);
  T.select(-2, 3).select(-1, 3).fill_(1.0);
  return T;
}

}  // namespace nn
}  // namespace scal3r
