#include "scal3r/nn/cut3r_model.h"

#include <optional>

#include <cmath>
#include <regex>

#include "scal3r/nn/flop_counter.h"
#include "scal3r/nn/model_string.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {
namespace {

torch::Tensor PointsExp(const torch::Tensor& v) {
  const torch::Tensor d = v.norm(2, -1, true);
  return v / d.clamp_min(1e-8) * torch::expm1(d);
}

torch::Tensor ConfExp(const torch::Tensor& c) { return 1 + torch::exp(c); }

// [B, C, H, W] adapter output -> points, confidence (channels last).
void PointsAndConfidence(const torch::Tensor& out, bool force_positive_z, torch::Tensor* points,
                         torch::Tensor* conf) {
  // The final maps in float32 (under bf16 autocast the adapters' output is bfloat16).
  const torch::Tensor v = out.to(torch::kFloat32).permute({0, 2, 3, 1});
  torch::Tensor xyz = v.narrow(-1, 0, 3);
  if (force_positive_z) xyz = xyz * torch::sign(xyz.narrow(-1, 2, 1));
  *points = PointsExp(xyz);
  *conf = ConfExp(v.select(-1, 3));
}

torch::Tensor RgbFromLogits(const torch::Tensor& out) {
  const torch::Tensor v = out.to(torch::kFloat32).permute({0, 2, 3, 1});
  return ((torch::sigmoid(v) * (1 - 2e-6) + 1e-6) - 0.5) * 2;
}

torch::Tensor CameraPoseFromRaw(const torch::Tensor& raw7) {
  const torch::Tensor t = raw7.narrow(-1, 0, 3);
  const torch::Tensor n = t.norm(2, -1, true);
  const torch::Tensor trans = t / n.clamp_min(1e-8) * torch::expm1(n);
  torch::Tensor q = raw7.narrow(-1, 3, 4);
  q = q / q.norm(2, -1, true).clamp_min(1e-12);
  q = torch::where(q.narrow(-1, 0, 1) < 0, -q, q);
  return torch::cat({trans, q}, -1);
}

// [B, T, 2] tensor filled with -1 (camera token and query positions).
torch::Tensor NegativePositions(int64_t batch, int64_t count, const torch::Device& device) {
  return torch::full({batch, count, 2}, -1, torch::TensorOptions().dtype(torch::kInt64).device(device));
}

// Pixel shuffle of token features: [B, N, C*p*p] -> [B, C, H, W].
torch::Tensor TokensToPixels(const torch::Tensor& tokens, int64_t gh, int64_t gw, int64_t patch) {
  const torch::Tensor grid = tokens.transpose(1, 2).reshape({tokens.size(0), tokens.size(2), gh, gw});
  return torch::pixel_shuffle(grid, patch);
}

int64_t Shape(const std::map<std::string, std::vector<int64_t>>& shapes, const std::string& key,
              size_t dim, int64_t fallback) {
  const auto it = shapes.find(key);
  if (it == shapes.end() || it->second.size() <= dim) return fallback;
  return it->second[dim];
}

}  // namespace

Cut3rConfig Cut3rConfig::FromModelString(const std::string& model_string) {
  const PyValue call = ParsePyExpression(model_string);
  const std::map<std::string, PyValue> kw = ConstructorKwargs(call);
  Cut3rConfig c;
  const auto get_int = [&](const char* name, int64_t* out) {
    const auto it = kw.find(name);
    if (it != kw.end()) *out = it->second.AsInt(name);
  };
  const auto get_bool = [&](const char* name, bool* out) {
    const auto it = kw.find(name);
    if (it != kw.end()) *out = it->second.AsBool(name);
  };
  get_int("patch_size", &c.patch_size);
  get_int("enc_embed_dim", &c.enc_embed_dim);
  get_int("enc_depth", &c.enc_depth);
  get_int("enc_num_heads", &c.enc_num_heads);
  get_int("dec_embed_dim", &c.dec_embed_dim);
  get_int("dec_depth", &c.dec_depth);
  get_int("dec_num_heads", &c.dec_num_heads);
  get_int("state_size", &c.state_size);
  get_int("state_dec_num_heads", &c.state_dec_num_heads);
  get_int("local_mem_size", &c.local_mem_size);
  get_int("ray_enc_depth", &c.ray_enc_depth);
  get_int("num_prompt_tokens", &c.num_prompt_tokens);
  if (const auto it = kw.find("mlp_ratio"); it != kw.end()) {
    c.mlp_ratio = static_cast<int64_t>(it->second.AsDouble("mlp_ratio"));
  }
  get_bool("rgb_head", &c.rgb_head);
  get_bool("pose_head", &c.pose_head);
  get_bool("use_mask_attention", &c.use_mask_attention);
  if (const auto it = kw.find("head_type"); it != kw.end()) c.head_type = it->second.AsString("head_type");
  SCAL3R_THROW_CHECK(c.head_type == "dpt" || c.head_type == "linear")
      << "model string: head_type '" << c.head_type << "' is not supported (dpt or linear)";
  std::string output_mode = "pts3d";
  if (const auto it = kw.find("output_mode"); it != kw.end()) output_mode = it->second.AsString("output_mode");
  c.relative_pose = output_mode.find("relative_pose") != std::string::npos;
  std::string pos_embed = "cosine";
  if (const auto it = kw.find("pos_embed"); it != kw.end()) pos_embed = it->second.AsString("pos_embed");
  SCAL3R_THROW_CHECK(pos_embed.rfind("RoPE", 0) == 0)
      << "model string: pos_embed '" << pos_embed << "' is not supported (RoPE<base> only)";
  c.rope_base = std::stod(pos_embed.substr(4));
  if (const auto it = kw.find("state_pe"); it != kw.end()) {
    SCAL3R_THROW_CHECK(it->second.AsString("state_pe") == "2d")
        << "model string: state_pe '" << it->second.text << "' is not supported (2d only)";
  }
  for (const char* mode : {"depth_mode", "conf_mode", "pose_mode"}) {
    if (const auto it = kw.find(mode); it != kw.end()) {
      SCAL3R_THROW_CHECK(it->second.kind == PyValue::Kind::kTuple && !it->second.items.empty() &&
                         it->second.items[0].kind == PyValue::Kind::kString &&
                         it->second.items[0].text == "exp")
          << "model string: " << mode << " must be ('exp', ...)";
    }
  }
  if (const auto it = kw.find("conf_mode"); it != kw.end() && it->second.items.size() >= 2) {
    SCAL3R_THROW_CHECK(it->second.items[1].AsDouble("conf_mode vmin") == 1.0)
        << "model string: conf_mode vmin other than 1 is not supported";
  }
  SCAL3R_THROW_CHECK(c.enc_embed_dim % c.enc_num_heads == 0 && c.dec_embed_dim % c.dec_num_heads == 0 &&
                     c.dec_embed_dim % c.state_dec_num_heads == 0)
      << "model string: embedding dims must be divisible by their head counts";
  return c;
}

void Cut3rConfig::InferFromShapes(const std::map<std::string, std::vector<int64_t>>& s) {
  enc_mlp_hidden = Shape(s, "enc_blocks.0.mlp.fc1.weight", 0, enc_mlp_hidden);
  dec_mlp_hidden = Shape(s, "dec_blocks.0.mlp.fc1.weight", 0, dec_mlp_hidden);
  if (s.count("prev_pose_proj.weight") > 0) prev_pose_proj_mlp = false;
  prev_pose_proj_hidden = Shape(s, "prev_pose_proj.fc1.weight", 0, prev_pose_proj_hidden);
  pose_head_hidden = Shape(s, "downstream_head.pose_head.mlp.fc1.weight", 0, pose_head_hidden);
  relative_pose_head_hidden =
      Shape(s, "downstream_head.relative_pose_head.mlp.fc1.weight", 0, relative_pose_head_hidden);
  linear_head_hidden = Shape(s, "downstream_head.proj.fc1.weight", 0, linear_head_hidden);
  int64_t depth = 0;
  while (s.count("downstream_head.final_transform." + std::to_string(depth) + ".attn.qkv.weight")) ++depth;
  if (depth > 0) final_transform_depth = depth;
  const std::string dpt = "downstream_head.dpt_self.";
  for (size_t i = 0; i < 4; ++i) {
    dpt_layer_dims[i] =
        Shape(s, dpt + "act_postprocess." + std::to_string(i) + ".0.weight", 0, dpt_layer_dims[i]);
  }
  dpt_feature_dim = Shape(s, dpt + "scratch.layer1_rn.weight", 0, dpt_feature_dim);
  dpt_head_dim = Shape(s, dpt + "head.0.weight", 0, dpt_head_dim);
  dpt_last_dim = Shape(s, dpt + "head.2.weight", 0, dpt_last_dim);
}

int64_t Cut3rConfig::StateGridWidth() const {
  int64_t width = static_cast<int64_t>(std::sqrt(static_cast<double>(state_size)));
  if (width % 2 == 1) ++width;
  return width;
}

PoseRetrieverImpl::PoseRetrieverImpl(int64_t enc_dim, int64_t dim, int64_t num_slots,
                                     int64_t num_heads, int64_t mlp_ratio) {
  mem = register_parameter("mem", torch::randn({1, num_slots, 2 * dim}) * 0.2);
  masked_token = register_parameter("masked_token", torch::randn({1, 1, dim}) * 0.2);
  proj_q = register_module("proj_q", torch::nn::Linear(enc_dim, dim));
  write_blocks = register_module("write_blocks", torch::nn::ModuleList());
  read_blocks = register_module("read_blocks", torch::nn::ModuleList());
  for (int k = 0; k < 2; ++k) {
    write_blocks->push_back(DecoderBlock(2 * dim, num_heads, mlp_ratio * 2 * dim));
    read_blocks->push_back(DecoderBlock(2 * dim, num_heads, mlp_ratio * 2 * dim));
  }
}

torch::Tensor PoseRetrieverImpl::Inquire(const torch::Tensor& g, const torch::Tensor& memory) {
  const int64_t B = g.size(0);
  const torch::Tensor a = proj_q(g);
  torch::Tensor z = torch::cat({a, masked_token.expand({B, 1, masked_token.size(2)})}, -1);
  for (const auto& block : *read_blocks) {
    z = block->as<DecoderBlock>()->forward(z, memory, torch::Tensor(), torch::Tensor(), nullptr);
  }
  return z.narrow(-1, a.size(-1), a.size(-1));
}

torch::Tensor PoseRetrieverImpl::UpdateMemory(const torch::Tensor& memory, const torch::Tensor& g,
                                              const torch::Tensor& camera_token) {
  const torch::Tensor w = torch::cat({proj_q(g), camera_token}, -1);
  torch::Tensor out = memory;
  for (const auto& block : *write_blocks) {
    out = block->as<DecoderBlock>()->forward(out, w, torch::Tensor(), torch::Tensor(), nullptr);
  }
  return out;
}

PoseMlpHeadImpl::PoseMlpHeadImpl(int64_t in, int64_t hidden, int64_t out) {
  mlp = register_module("mlp", Mlp(in, hidden, out));
}

Cut3rHeadImpl::Cut3rHeadImpl(const Cut3rConfig& c) : config(c) {
  rope.base = c.rope_base;
  const int64_t D = c.dec_embed_dim;
  const int64_t hidden4 = c.mlp_ratio * D;
  if (c.head_type == "dpt") {
    DptOptions o;
    o.hook_dims = {c.enc_embed_dim, D, D, D};
    o.layer_dims = c.dpt_layer_dims;
    o.feature_dim = c.dpt_feature_dim;
    o.head_dim = c.dpt_head_dim;
    o.last_dim = c.dpt_last_dim;
    o.patch_size = c.patch_size;
    o.out_channels = 4;
    dpt_self = register_module("dpt_self", DptAdapter(o));
    dpt_cross = register_module("dpt_cross", DptAdapter(o));
    if (c.rgb_head) {
      o.out_channels = 3;
      dpt_rgb = register_module("dpt_rgb", DptAdapter(o));
    }
  } else {
    const int64_t hidden = c.linear_head_hidden > 0 ? c.linear_head_hidden : hidden4;
    const int64_t p2 = c.patch_size * c.patch_size;
    proj = register_module("proj", Mlp(D, hidden, 4 * p2));
    if (c.rgb_head) rgb_proj = register_module("rgb_proj", Mlp(D, hidden, 3 * p2));
    cross_proj = register_module("cross_proj", Mlp(D, hidden, 4 * p2));
  }
  final_transform = register_module("final_transform", torch::nn::ModuleList());
  for (int64_t k = 0; k < c.final_transform_depth; ++k) {
    final_transform->push_back(ModulationBlock(D, c.dec_num_heads, c.DecMlpHidden()));
  }
  if (c.pose_head) {
    pose_head = register_module(
        "pose_head", PoseMlpHead(D, c.pose_head_hidden > 0 ? c.pose_head_hidden : hidden4, 7));
  }
  if (c.relative_pose) {
    relative_pose_head = register_module(
        "relative_pose_head",
        PoseMlpHead(D, c.relative_pose_head_hidden > 0 ? c.relative_pose_head_hidden : hidden4, 9));
  }
}

HeadOutput Cut3rHeadImpl::forward(const std::vector<torch::Tensor>& hooks, const torch::Tensor& pos,
                                  int64_t height, int64_t width) {
  HeadOutput out;
  const torch::Tensor& last = hooks[3];
  const torch::Tensor c = last.select(1, 0);                    // [B, D]
  const torch::Tensor t = last.narrow(1, 1, last.size(1) - 1);  // [B, N, D]
  if (pose_head) {
    // In float32 even under autocast, as the relative-pose head.
    c10::impl::ExcludeDispatchKeyGuard no_autocast(c10::autocast_dispatch_keyset);
    out.pose_raw7 = pose_head(c.to(torch::kFloat32));
    out.camera_pose = CameraPoseFromRaw(out.pose_raw7);
  }
  torch::Tensor t_cross = t;
  for (const auto& block : *final_transform) {
    t_cross = block->as<ModulationBlock>()->forward(t_cross, c, pos, &rope);
  }
  if (config.head_type == "dpt") {
    PointsAndConfidence(dpt_self->forward({hooks[0], hooks[1], hooks[2], t}, height, width), false,
                        &out.pts3d_in_self_view, &out.conf_self);
    if (dpt_rgb) out.rgb = RgbFromLogits(dpt_rgb->forward({hooks[0], hooks[1], hooks[2], t}, height, width));
    PointsAndConfidence(dpt_cross->forward({hooks[0], hooks[1], hooks[2], t_cross}, height, width), false,
                        &out.pts3d_in_other_view, &out.conf);
  } else {
    const int64_t p = config.patch_size, gh = height / p, gw = width / p;
    PointsAndConfidence(TokensToPixels(proj(t), gh, gw, p), true, &out.pts3d_in_self_view,
                        &out.conf_self);
    if (rgb_proj) out.rgb = RgbFromLogits(TokensToPixels(rgb_proj(t), gh, gw, p));
    PointsAndConfidence(TokensToPixels(cross_proj(t_cross), gh, gw, p), false,
                        &out.pts3d_in_other_view, &out.conf);
  }
  return out;
}

Cut3rModelImpl::Cut3rModelImpl(const Cut3rConfig& c) : config(c) {
  rope.base = c.rope_base;
  const int64_t E = c.enc_embed_dim, D = c.dec_embed_dim;
  pose_token = register_parameter("pose_token", torch::randn({1, 1, D}) * 0.02);
  masked_img_token = register_parameter("masked_img_token", torch::randn({1, E}) * 0.02);
  masked_ray_map_token = register_parameter("masked_ray_map_token", torch::randn({1, E}) * 0.02);
  if (c.relative_pose) {
    relative_pose_token = register_parameter("relative_pose_token",
                                             torch::randn({1, c.num_prompt_tokens, D}) * 0.02);
  }
  patch_embed = register_module("patch_embed", PatchEmbed(3, E, c.patch_size));
  patch_embed_ray_map = register_module("patch_embed_ray_map", PatchEmbed(6, E, c.patch_size));
  enc_blocks = register_module("enc_blocks", torch::nn::ModuleList());
  for (int64_t k = 0; k < c.enc_depth; ++k) {
    enc_blocks->push_back(EncoderBlock(E, c.enc_num_heads, c.EncMlpHidden(), /*round=*/true));
  }
  enc_norm = register_module("enc_norm", MakeLayerNorm(E));
  enc_blocks_ray_map = register_module("enc_blocks_ray_map", torch::nn::ModuleList());
  for (int64_t k = 0; k < c.ray_enc_depth; ++k) {
    enc_blocks_ray_map->push_back(EncoderBlock(E, c.enc_num_heads, c.EncMlpHidden(), true));
  }
  enc_norm_ray_map = register_module("enc_norm_ray_map", MakeLayerNorm(E));
  register_tokens = register_module("register_tokens", torch::nn::Embedding(c.state_size, E));
  decoder_embed_state = register_module("decoder_embed_state", torch::nn::Linear(E, D));
  dec_blocks_state = register_module("dec_blocks_state", torch::nn::ModuleList());
  dec_blocks = register_module("dec_blocks", torch::nn::ModuleList());
  for (int64_t k = 0; k < c.dec_depth; ++k) {
    dec_blocks_state->push_back(DecoderBlock(D, c.state_dec_num_heads, c.DecMlpHidden()));
    dec_blocks->push_back(DecoderBlock(D, c.dec_num_heads, c.DecMlpHidden()));
  }
  dec_norm_state = register_module("dec_norm_state", MakeLayerNorm(D));
  decoder_embed = register_module("decoder_embed", torch::nn::Linear(E, D));
  dec_norm = register_module("dec_norm", MakeLayerNorm(D));
  pose_retriever = register_module(
      "pose_retriever", PoseRetriever(E, D, c.local_mem_size, c.dec_num_heads, c.mlp_ratio));
  downstream_head = register_module("downstream_head", Cut3rHead(c));
  if (c.relative_pose) {
    if (c.prev_pose_proj_mlp) {
      prev_pose_proj_mlp = register_module(
          "prev_pose_proj",
          Mlp(D, c.prev_pose_proj_hidden > 0 ? c.prev_pose_proj_hidden : c.mlp_ratio * D, D));
    } else {
      prev_pose_proj_linear = register_module("prev_pose_proj", torch::nn::Linear(D, D));
    }
  }
}

std::pair<torch::Tensor, torch::Tensor> Cut3rModelImpl::Encode(const torch::Tensor& image) {
  const int64_t p = config.patch_size;
  const int64_t B = image.size(0), gh = image.size(2) / p, gw = image.size(3) / p;
  SCAL3R_THROW_CHECK(image.size(2) % p == 0 && image.size(3) % p == 0 && image.size(1) == 3)
      << "image must be [B, 3, H, W] with H and W multiples of " << p << " (got " << image.sizes()
      << ")";
  torch::Tensor x = patch_embed(image);
  const auto opts = torch::TensorOptions().dtype(torch::kInt64).device(image.device());
  const torch::Tensor rows = torch::arange(gh, opts).repeat_interleave(gw);
  const torch::Tensor cols = torch::arange(gw, opts).repeat({gh});
  const torch::Tensor pos = torch::stack({rows, cols}, -1).unsqueeze(0).expand({B, gh * gw, 2});
  for (const auto& block : *enc_blocks) x = block->as<EncoderBlock>()->forward(x, pos, &rope);
  return {enc_norm(x), pos};
}

torch::Tensor Cut3rModelImpl::InitialState() {
  return decoder_embed_state(register_tokens->weight).unsqueeze(0);
}

torch::Tensor Cut3rModelImpl::StatePositions() {
  const int64_t width = config.StateGridWidth();
  const auto opts = torch::TensorOptions().dtype(torch::kInt64).device(pose_token.device());
  const torch::Tensor i = torch::arange(config.state_size, opts);
  return torch::stack({i.div(width, "floor"), i.remainder(width)}, -1).unsqueeze(0);
}

torch::Tensor Cut3rModelImpl::RelativePosesFromRaw(const torch::Tensor& raw9) { return PoseFromRaw9(raw9); }

Cut3rFrameOutput Cut3rModelImpl::ForwardFrame(const torch::Tensor& image, const torch::Tensor& state,
                                              const torch::Tensor& mem, bool use_pose_token,
                                              const std::vector<torch::Tensor>& reference_tokens,
                                              const Cut3rForwardOptions& options) {
  const bool record_intermediates = options.record_intermediates;
  Cut3rTimings* timings = options.timings;
  Cut3rFrameOutput out;
  Timer timer;
  StageScope stage("encoder");  // for FlopCounter and libtorch's profiler
  const int64_t B = image.size(0), H = image.size(2), W = image.size(3);
  const int64_t D = config.dec_embed_dim;
  const auto [F, ppos] = Encode(image);
  const int64_t N = F.size(1);
  if (timings != nullptr) {
    timings->encoder_s = timer.ElapsedSeconds();
    timer.Restart();
  }
  stage.Begin("decoder");
  const torch::Tensor g = F.mean(1, true);  // [B, 1, Ce]
  const torch::Tensor camera_in =
      use_pose_token ? pose_token.expand({B, 1, D}) : pose_retriever->Inquire(g, mem);
  out.camera_token_in = camera_in.select(1, 0);

  // Relative-pose queries: base token + Proj(reference camera token), k = 0 first.
  const int64_t K = static_cast<int64_t>(reference_tokens.size());
  SCAL3R_THROW_CHECK(K == 0 || config.relative_pose)
      << "this model has no relative-pose queries (output_mode without relative_pose)";
  torch::Tensor queries;
  if (K > 0) {
    std::vector<torch::Tensor> qs;
    for (int64_t k = 0; k < K; ++k) {
      const torch::Tensor& c = reference_tokens[static_cast<size_t>(k)];  // [B, D]
      const torch::Tensor proj =
          prev_pose_proj_mlp ? prev_pose_proj_mlp(c) : prev_pose_proj_linear(c);
      const int64_t base = std::min<int64_t>(k, relative_pose_token.size(1) - 1);
      qs.push_back(relative_pose_token.select(1, base) + proj);
    }
    queries = torch::stack(qs, 1);  // [B, K, D]
    out.query_tokens = queries;
  }

  torch::Tensor x = torch::cat({camera_in, decoder_embed(F)}, 1);
  torch::Tensor xpos = torch::cat({NegativePositions(B, 1, image.device()), ppos}, 1);
  if (K > 0) {
    x = torch::cat({x, queries}, 1);
    xpos = torch::cat({xpos, NegativePositions(B, K, image.device())}, 1);
  }
  const int64_t masked = config.use_mask_attention ? K : 0;
  torch::Tensor s = state.expand({B, state.size(1), state.size(2)});
  const torch::Tensor spos = StatePositions().expand({B, config.state_size, 2});
  std::vector<torch::Tensor> xs;
  torch::Tensor split_queries;  // split mode: the query rows after the last layer
  const bool split = query_rows_only_graph && K > 0 && masked == K && torch::GradMode::is_enabled();
  SCAL3R_THROW_CHECK(!(split && options.state_attention))
      << "the state attention signal is not computed in the query-rows-only training mode";
  if (split) {
    const int64_t Nb = x.size(1) - K;
    torch::Tensor xb = x.narrow(1, 0, Nb), q = x.narrow(1, Nb, K);
    const torch::Tensor xbpos = xpos.narrow(1, 0, Nb), qpos = xpos.narrow(1, Nb, K);
    for (int64_t l = 0; l < config.dec_depth; ++l) {
      torch::Tensor s_next, xb_next;
      {
        torch::NoGradGuard no_grad;
        s_next = dec_blocks_state[l]->as<DecoderBlock>()->forward(s, xb, spos, xbpos, &rope, 0, 0);
        xb_next = dec_blocks[l]->as<DecoderBlock>()->forward(xb, s, xbpos, spos, &rope, 0, 0);
      }
      q = dec_blocks[l]->as<DecoderBlock>()->ForwardQueryRows(q, xb, s, qpos, xbpos, spos, &rope);
      s = s_next;
      xb = xb_next;
      xs.push_back(xb);  // backbone rows only: the heads read no query row
      if (record_intermediates) out.dec_state.push_back(s);
    }
    split_queries = q;
    x = xb;
  } else {
    AttentionProbe probe;
    probe.want_mean_logit = options.state_attention;
    probe.want_logits = options.state_attention && record_intermediates;
    for (int64_t l = 0; l < config.dec_depth; ++l) {
      const torch::Tensor s_next = dec_blocks_state[l]->as<DecoderBlock>()->forward(
          s, x, spos, xpos, &rope, 0, masked, options.state_attention ? &probe : nullptr);
      if (options.state_attention) {
        // Every layer has the same number of heads and keys: the mean of the per-layer means
        // over heads is the mean over layers x heads x keys.
        const torch::Tensor layer_mean = probe.mean_logit.mean(1);  // [B, S]
        out.state_attention = l == 0 ? layer_mean : out.state_attention + layer_mean;
        if (probe.want_logits) out.state_cross_logits.push_back(probe.logits);
      }
      const torch::Tensor x_next =
          dec_blocks[l]->as<DecoderBlock>()->forward(x, s, xpos, spos, &rope, masked, 0);
      s = s_next;
      x = x_next;
      xs.push_back(x);
      if (record_intermediates) out.dec_state.push_back(s);
    }
    if (options.state_attention) out.state_attention = out.state_attention / static_cast<double>(config.dec_depth);
  }
  s = dec_norm_state(s);
  {
    // In split mode x holds the backbone rows: normalised without a graph, the queries apart.
    std::optional<torch::NoGradGuard> no_grad;
    if (split) no_grad.emplace();
    x = dec_norm(x);
  }
  xs.back() = x;
  if (record_intermediates) {
    out.dec_state.back() = s;
    out.dec_img = xs;
    out.enc_tokens = F;
    out.patch_pos = ppos;
  }
  out.new_state = s;
  out.camera_token = x.select(1, 0);
  out.new_mem = pose_retriever->UpdateMemory(mem.expand({B, mem.size(1), mem.size(2)}), g,
                                             x.narrow(1, 0, 1));

  if (timings != nullptr) {
    timings->decoder_s = timer.ElapsedSeconds();
    timer.Restart();
  }
  stage.Begin("heads");
  const int64_t h1 = config.dec_depth * 2 / 4, h2 = config.dec_depth * 3 / 4;
  const std::vector<torch::Tensor> hooks = {F, xs[static_cast<size_t>(h1 - 1)].narrow(1, 1, N),
                                            xs[static_cast<size_t>(h2 - 1)].narrow(1, 1, N),
                                            x.narrow(1, 0, 1 + N)};
  out.head = downstream_head->forward(hooks, ppos, H, W);
  if (K > 0) {
    const torch::Tensor query_rows = split ? dec_norm(split_queries) : x.narrow(1, 1 + N, K);
    out.rel_pose_head_in = query_rows + queries;
    {
      // The relative-pose head runs in float32 even under (bf16) autocast, as in the reference.
      c10::impl::ExcludeDispatchKeyGuard no_autocast(c10::autocast_dispatch_keyset);
      out.rel_pose_raw9 = downstream_head->relative_pose_head(out.rel_pose_head_in.to(torch::kFloat32));
    }
    out.relative_poses = RelativePosesFromRaw(out.rel_pose_raw9);
  } else {
    out.query_tokens = torch::zeros({B, 0, D}, image.options());
    out.rel_pose_head_in = torch::zeros({B, 0, D}, image.options());
    out.rel_pose_raw9 = torch::zeros({B, 0, 9}, image.options());
    out.relative_poses = torch::zeros({B, 0, 4, 4}, image.options());
  }
  if (timings != nullptr) timings->head_s = timer.ElapsedSeconds();
  return out;
}

void Cut3rModelImpl::SetRopeIdentityForNegative(bool identity) {
  rope.identity_for_negative = identity;
  downstream_head->rope.identity_for_negative = identity;
}

}  // namespace nn
}  // namespace scal3r
