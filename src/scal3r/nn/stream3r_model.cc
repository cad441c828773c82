#include "scal3r/nn/stream3r_model.h"

#include <cmath>
#include <regex>
#include <set>

#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {
namespace nn {
namespace {

namespace F = torch::nn::functional;

torch::nn::Conv2d Conv(int64_t in, int64_t out, int64_t k, int64_t stride = 1, int64_t pad = 0, bool bias = true) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, k).stride(stride).padding(pad).bias(bias));
}

torch::Tensor Resize(const torch::Tensor& x, int64_t h, int64_t w) {
  return F::interpolate(x, F::InterpolateFuncOptions()
                               .size(std::vector<int64_t>{h, w})
                               .mode(torch::kBilinear)
                               .align_corners(true));
}

// [B, N, C] -> [B, H, N, C/H] and back.
torch::Tensor SplitHeads(const torch::Tensor& x, int64_t heads) {
  return x.reshape({x.size(0), x.size(1), heads, x.size(2) / heads}).permute({0, 2, 1, 3});
}
torch::Tensor MergeHeads(const torch::Tensor& x) {
  return x.permute({0, 2, 1, 3}).reshape({x.size(0), x.size(2), x.size(1) * x.size(3)});
}

// sin/cos embedding of positions [M] with E channels: [sin(p w_k), cos(p w_k)], w_k = 1/100^(k/(E/2)),
// in float64 (VGGT's make_sincos_pos_embed), returned as float32.
torch::Tensor SinCos(int64_t E, const torch::Tensor& pos) {
  const auto dbl = torch::TensorOptions().dtype(torch::kFloat64).device(pos.device());
  torch::Tensor omega = torch::arange(E / 2, dbl) / (static_cast<double>(E) / 2.0);
  omega = 1.0 / torch::pow(100.0, omega);
  const torch::Tensor out = pos.to(torch::kFloat64).reshape({-1, 1}) * omega.reshape({1, -1});
  return torch::cat({torch::sin(out), torch::cos(out)}, 1).to(torch::kFloat32);
}

// VGGT's UV position embedding of a C x h x w map for an image of aspect ratio `aspect`
// (width / height), times 0.1: [1, C, h, w].
torch::Tensor UvEmbedding(int64_t C, int64_t h, int64_t w, double aspect, const torch::TensorOptions& opts) {
  const double diag = std::sqrt(aspect * aspect + 1.0);
  const double span_x = aspect / diag, span_y = 1.0 / diag;
  const double wx = span_x * static_cast<double>(w - 1) / static_cast<double>(w);
  const double hy = span_y * static_cast<double>(h - 1) / static_cast<double>(h);
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32).device(opts.device());
  const torch::Tensor x = torch::linspace(-wx, wx, w, f32);
  const torch::Tensor y = torch::linspace(-hy, hy, h, f32);
  const torch::Tensor uu = x.reshape({1, w}).expand({h, w}).reshape({-1});
  const torch::Tensor vv = y.reshape({h, 1}).expand({h, w}).reshape({-1});
  const torch::Tensor emb = torch::cat({SinCos(C / 2, uu), SinCos(C / 2, vv)}, 1);  // [h*w, C]
  return (emb.reshape({h, w, C}).permute({2, 0, 1}).unsqueeze(0) * 0.1).to(opts.dtype());
}

// softmax(q k^T / sqrt(d)) v over blocks of query rows, so that a score block holds at most
// ~4 M floats: with a long KV cache the full score matrix (heads x P x cached tokens) would be
// gigabytes, and the row blocks give the same rows (each row's softmax is independent).
torch::Tensor ChunkedAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v) {
  // The scale goes on q (N x D) rather than on the scores (N x M): the same up to rounding.
  const torch::Tensor qs = q * (1.0 / std::sqrt(static_cast<double>(q.size(-1))));
  const torch::Tensor kt = k.transpose(-2, -1);
  const int64_t Nq = q.size(2);
  const int64_t per_row = q.size(0) * q.size(1) * k.size(2);
  const int64_t rows = std::max<int64_t>(1, (int64_t{1} << 22) / std::max<int64_t>(1, per_row));
  if (rows >= Nq) return torch::matmul(torch::softmax(torch::matmul(qs, kt), -1), v);
  std::vector<torch::Tensor> blocks;
  for (int64_t r = 0; r < Nq; r += rows) {
    const torch::Tensor qb = qs.narrow(2, r, std::min(rows, Nq - r));
    blocks.push_back(torch::matmul(torch::softmax(torch::matmul(qb, kt), -1), v));
  }
  return torch::cat(blocks, 2);
}

// cache ++ (k, v) along the tokens, in the cache's spare capacity when it has some.
KvPair AppendToCache(const KvPair& cache, const torch::Tensor& k, const torch::Tensor& v) {
  const int64_t len = cache.k.size(2), n = k.size(2);
  const bool in_buffer = cache.k_buf.defined() && cache.k.data_ptr() == cache.k_buf.data_ptr() &&
                         cache.v.data_ptr() == cache.v_buf.data_ptr() && len + n <= cache.k_buf.size(2);
  KvPair out;
  if (in_buffer) {
    out.k_buf = cache.k_buf;
    out.v_buf = cache.v_buf;
  } else {
    const int64_t capacity = std::max<int64_t>(len + n, ((len + n) * 5 / 4 + n - 1) / n * n);
    std::vector<int64_t> shape = cache.k.sizes().vec();
    shape[2] = capacity;
    out.k_buf = torch::empty(shape, cache.k.options());
    out.v_buf = torch::empty(shape, cache.v.options());
    out.k_buf.narrow(2, 0, len).copy_(cache.k);
    out.v_buf.narrow(2, 0, len).copy_(cache.v);
  }
  out.k_buf.narrow(2, len, n).copy_(k);
  out.v_buf.narrow(2, len, n).copy_(v);
  out.k = out.k_buf.narrow(2, 0, len + n);
  out.v = out.v_buf.narrow(2, 0, len + n);
  return out;
}

int64_t CountIndexed(const std::map<std::string, std::vector<int64_t>>& shapes, const std::string& prefix) {
  std::set<int64_t> ids;
  for (const auto& [key, shape] : shapes) {
    if (key.compare(0, prefix.size(), prefix) != 0) continue;
    const size_t dot = key.find('.', prefix.size());
    if (dot == std::string::npos) continue;
    try {
      ids.insert(std::stoll(key.substr(prefix.size(), dot - prefix.size())));
    } catch (const std::exception&) {
    }
  }
  return static_cast<int64_t>(ids.size());
}

const std::vector<int64_t>* Shape(const std::map<std::string, std::vector<int64_t>>& shapes, const std::string& key) {
  const auto it = shapes.find(key);
  return it == shapes.end() ? nullptr : &it->second;
}

std::vector<int64_t> RequireShape(const std::map<std::string, std::vector<int64_t>>& shapes, const std::string& key,
                                  size_t rank) {
  const auto* s = Shape(shapes, key);
  SCAL3R_THROW_CHECK(s != nullptr) << "not a STream3R checkpoint: no tensor " << key;
  SCAL3R_THROW_CHECK(s->size() == rank) << "checkpoint tensor " << key << " has rank " << s->size() << ", expected " << rank;
  return *s;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Config

void Stream3rConfig::ApplyJson(const nlohmann::json& j_in) {
  const nlohmann::json& j = j_in.contains("model") && j_in["model"].is_object() ? j_in["model"] : j_in;
  const auto get_int = [&](const char* key, int64_t* out) {
    if (!j.contains(key)) return;
    SCAL3R_THROW_CHECK(j[key].is_number_integer()) << "config key '" << key << "' must be an integer, got " << j[key].dump();
    *out = j[key].get<int64_t>();
  };
  get_int("patch_size", &patch_size);
  get_int("embed_dim", &embed_dim);
  get_int("dino_heads", &dino_heads);
  get_int("agg_heads", &num_heads);
  get_int("cam_heads", &cam_heads);
  get_int("cam_iterations", &cam_iterations);
  get_int("dpt_features", &dpt_features);
  get_int("num_rel_pose_tokens", &num_rel_pose_tokens);
  get_int("dino_depth", &dino_depth);
  get_int("agg_depth", &depth);
  get_int("num_register_tokens", &num_register_tokens);
  get_int("cam_trunk_depth", &cam_trunk_depth);
  const auto get_ratio = [&](const char* key, int64_t width, int64_t* out) {
    if (!j.contains(key)) return;
    SCAL3R_THROW_CHECK(j[key].is_number()) << "config key '" << key << "' must be a number, got " << j[key].dump();
    *out = static_cast<int64_t>(std::llround(j[key].get<double>() * static_cast<double>(width)));
  };
  get_ratio("dino_mlp_ratio", embed_dim, &dino_mlp_hidden);
  get_ratio("agg_mlp_ratio", embed_dim, &mlp_hidden);
  get_ratio("cam_mlp_ratio", 2 * embed_dim, &cam_mlp_hidden);
  if (j.contains("embed_dim")) {
    // Widths that follow the embedding width in the reference's constructors.
    pose_branch_hidden = embed_dim;
    prev_pose_proj_hidden = 4 * embed_dim;
    rel_pose_decoder_hidden = 8 * embed_dim;
  }
  if (j.contains("dpt_out_channels")) {
    SCAL3R_THROW_CHECK(j["dpt_out_channels"].is_array() && j["dpt_out_channels"].size() == 4)
        << "config key 'dpt_out_channels' must be a list of 4 widths, got " << j["dpt_out_channels"].dump();
    dpt_out_channels = j["dpt_out_channels"].get<std::vector<int64_t>>();
  }
  get_int("max_ref_frames", &max_ref_frames);
  if (j.contains("rope_freq")) {
    SCAL3R_THROW_CHECK(j["rope_freq"].is_number()) << "config key 'rope_freq' must be a number";
    rope_freq = j["rope_freq"].get<double>();
  }
  if (j.contains("use_rel_pose_prompt")) {
    SCAL3R_THROW_CHECK(j["use_rel_pose_prompt"].is_boolean()) << "config key 'use_rel_pose_prompt' must be a boolean";
    rel_pose = j["use_rel_pose_prompt"].get<bool>();
  }
  if (j.contains("dpt_layers")) {
    SCAL3R_THROW_CHECK(j["dpt_layers"].is_array() && j["dpt_layers"].size() == 4)
        << "config key 'dpt_layers' must be a list of 4 layer indices, got " << j["dpt_layers"].dump();
    dpt_layers = j["dpt_layers"].get<std::vector<int64_t>>();
  }
  if (j.contains("aa_order")) {
    SCAL3R_THROW_CHECK(j["aa_order"] == nlohmann::json::array({"frame", "global"}))
        << "config key 'aa_order' = " << j["aa_order"].dump() << " is not supported (only [\"frame\", \"global\"])";
  }
  if (j.contains("aa_block_size")) {
    SCAL3R_THROW_CHECK(j["aa_block_size"] == 1) << "config key 'aa_block_size' = " << j["aa_block_size"].dump()
                                               << " is not supported (only 1)";
  }
}

void Stream3rConfig::InferFromShapes(const std::map<std::string, std::vector<int64_t>>& s) {
  const auto cam = RequireShape(s, "aggregator.camera_token", 4);
  embed_dim = cam[3];
  num_register_tokens = RequireShape(s, "aggregator.register_token", 4)[2];
  patch_size = RequireShape(s, "aggregator.patch_embed.patch_embed.proj.weight", 4)[2];
  const int64_t pos_entries = RequireShape(s, "aggregator.patch_embed.pos_embed", 3)[1] - 1;
  dino_pos_grid = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(pos_entries))));
  dino_registers = Shape(s, "aggregator.patch_embed.register_tokens") ? (*Shape(s, "aggregator.patch_embed.register_tokens"))[1] : 0;
  dino_depth = CountIndexed(s, "aggregator.patch_embed.blocks.");
  dino_mlp_hidden = RequireShape(s, "aggregator.patch_embed.blocks.0.mlp.fc1.weight", 2)[0];
  depth = CountIndexed(s, "aggregator.frame_blocks.");
  SCAL3R_THROW_CHECK(CountIndexed(s, "aggregator.global_blocks.") == depth)
      << "checkpoint has " << depth << " frame blocks but " << CountIndexed(s, "aggregator.global_blocks.") << " global blocks";
  mlp_hidden = RequireShape(s, "aggregator.frame_blocks.0.mlp.fc1.weight", 2)[0];
  const int64_t head_dim = RequireShape(s, "aggregator.frame_blocks.0.attn.q_norm.weight", 1)[0];
  SCAL3R_THROW_CHECK(head_dim > 0 && embed_dim % head_dim == 0) << "q_norm width " << head_dim << " does not divide " << embed_dim;
  num_heads = embed_dim / head_dim;
  cam_trunk_depth = CountIndexed(s, "camera_head.trunk.");
  cam_mlp_hidden = RequireShape(s, "camera_head.trunk.0.mlp.fc1.weight", 2)[0];
  pose_branch_hidden = RequireShape(s, "camera_head.pose_branch.fc1.weight", 2)[0];
  point_head = Shape(s, "point_head.norm.weight") != nullptr;
  depth_head = Shape(s, "depth_head.norm.weight") != nullptr;
  const std::string dpt = point_head ? "point_head." : "depth_head.";
  if (point_head || depth_head) {
    dpt_features = RequireShape(s, dpt + "scratch.layer1_rn.weight", 4)[0];
    for (int i = 0; i < 4; ++i) dpt_out_channels[static_cast<size_t>(i)] = RequireShape(s, dpt + "projects." + std::to_string(i) + ".weight", 4)[0];
    dpt_hidden = RequireShape(s, dpt + "scratch.output_conv2.0.weight", 4)[0];
  }
  rel_pose = Shape(s, "aggregator.rel_pose_token") != nullptr;
  if (rel_pose) {
    num_rel_pose_tokens = RequireShape(s, "aggregator.rel_pose_token", 3)[1];
    prev_pose_proj_hidden = RequireShape(s, "aggregator.prev_pose_proj.fc1.weight", 2)[0];
    rel_pose_decoder_hidden = RequireShape(s, "camera_head.rel_pose_decoder.mlp.fc1.weight", 2)[0];
  }
}

bool Stream3rConfig::Check() const {
  SCAL3R_CHECK_OPTION_GT(embed_dim, 0);
  SCAL3R_CHECK_OPTION_GT(depth, 0);
  SCAL3R_CHECK_OPTION_GT(num_heads, 0);
  SCAL3R_CHECK_OPTION_GT(dino_heads, 0);
  SCAL3R_CHECK_OPTION_GT(cam_heads, 0);
  SCAL3R_CHECK_OPTION_GT(cam_iterations, 0);
  SCAL3R_CHECK_OPTION_GT(num_rel_pose_tokens, 0);
  SCAL3R_CHECK_OPTION_GE(max_ref_frames, 0);
  SCAL3R_THROW_CHECK(embed_dim % dino_heads == 0) << "DINOv2 heads " << dino_heads << " do not divide width " << embed_dim;
  SCAL3R_THROW_CHECK((2 * embed_dim) % cam_heads == 0) << "camera-head heads " << cam_heads << " do not divide width " << 2 * embed_dim;
  SCAL3R_THROW_CHECK(dpt_layers.size() == 4) << "4 DPT hook layers needed";
  for (const int64_t l : dpt_layers) {
    SCAL3R_THROW_CHECK(l >= 0 && l < depth) << "DPT hook layer " << l << " outside the aggregator's " << depth
                                            << " layers (a reduced model needs its config.json: dpt_layers)";
  }
  return true;
}

// ---------------------------------------------------------------------------------------------
// Blocks

Stream3rAttentionImpl::Stream3rAttentionImpl(int64_t dim, int64_t heads, bool qk_norm) : num_heads(heads) {
  qkv = register_module("qkv", torch::nn::Linear(dim, 3 * dim));
  proj = register_module("proj", torch::nn::Linear(dim, dim));
  if (qk_norm) {
    const int64_t hd = dim / heads;
    q_norm = register_module("q_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({hd}).eps(1e-5)));
    k_norm = register_module("k_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({hd}).eps(1e-5)));
  }
}

torch::Tensor Stream3rAttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& pos, const RopeOptions* rope,
                                             int64_t num_query_only, const KvPair* cache, KvPair* updated) {
  const int64_t B = x.size(0), N = x.size(1), C = x.size(2);
  const torch::Tensor qkv_out = qkv(x).reshape({B, N, 3, num_heads, C / num_heads}).permute({2, 0, 3, 1, 4});
  torch::Tensor q = qkv_out[0], k = qkv_out[1], v = qkv_out[2];  // [B, H, N, D]
  if (!q_norm.is_empty()) {
    q = q_norm(q);
    k = k_norm(k);
  }
  if (rope != nullptr && pos.defined()) {
    q = ApplyRope2d(q, pos, *rope);
    k = ApplyRope2d(k, pos, *rope);
  }
  if (num_query_only > 0) {
    k = k.narrow(2, 0, N - num_query_only);
    v = v.narrow(2, 0, N - num_query_only);
  }
  if (cache != nullptr && cache->k.defined()) {
    KvPair grown = AppendToCache(*cache, k, v);
    k = grown.k;
    v = grown.v;
    if (updated != nullptr) *updated = std::move(grown);
  } else if (updated != nullptr) {
    *updated = {k, v, torch::Tensor(), torch::Tensor()};
  }
  return proj(MergeHeads(ChunkedAttention(q, k, v)));
}

Stream3rBlockImpl::Stream3rBlockImpl(int64_t dim, int64_t heads, int64_t mlp_hidden, bool qk_norm, double eps) {
  norm1 = register_module("norm1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim}).eps(eps)));
  attn = register_module("attn", Stream3rAttention(dim, heads, qk_norm));
  ls1 = register_module("ls1", LayerScale(dim));
  norm2 = register_module("norm2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim}).eps(eps)));
  mlp = register_module("mlp", Mlp(dim, mlp_hidden, dim));
  ls2 = register_module("ls2", LayerScale(dim));
}

torch::Tensor Stream3rBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& pos, const RopeOptions* rope,
                                         int64_t num_query_only, const KvPair* cache, KvPair* updated) {
  torch::Tensor out = x + ls1(attn(norm1(x), pos, rope, num_query_only, cache, updated));
  return out + ls2(mlp(norm2(out)));
}

Stream3rCache Stream3rCache::Trimmed(int64_t window, int64_t P) const {
  if (window <= 0 || num_frames <= window + 1) return *this;
  Stream3rCache out;
  out.num_frames = window + 1;
  const auto trim = [&](const KvPair& kv, int64_t per_frame) {
    const int64_t n = kv.k.size(2);
    const int64_t tail = window * per_frame;
    return KvPair{torch::cat({kv.k.narrow(2, 0, per_frame), kv.k.narrow(2, n - tail, tail)}, 2),
                  torch::cat({kv.v.narrow(2, 0, per_frame), kv.v.narrow(2, n - tail, tail)}, 2)};
  };
  for (const KvPair& kv : aggregator) out.aggregator.push_back(trim(kv, P));
  for (const KvPair& kv : camera) out.camera.push_back(trim(kv, 1));
  return out;
}

int64_t Stream3rCache::Bytes() const {
  int64_t bytes = 0;
  for (const auto* list : {&aggregator, &camera}) {
    for (const KvPair& kv : *list) {
      if (kv.k_buf.defined()) {
        bytes += static_cast<int64_t>(kv.k_buf.nbytes() + kv.v_buf.nbytes());
      } else if (kv.k.defined()) {
        bytes += static_cast<int64_t>(kv.k.nbytes() + kv.v.nbytes());
      }
    }
  }
  return bytes;
}

// ---------------------------------------------------------------------------------------------
// Aggregator, camera head, DPT

Stream3rAggregatorImpl::Stream3rAggregatorImpl(const Stream3rConfig& c) : config(c) {
  const int64_t C = c.embed_dim;
  rope.base = c.rope_freq;
  Dinov2Options d;
  d.embed_dim = C;
  d.depth = c.dino_depth;
  d.num_heads = c.dino_heads;
  d.mlp_hidden = c.dino_mlp_hidden;
  d.patch_size = c.patch_size;
  d.pos_grid = c.dino_pos_grid;
  d.interpolate_offset = 0.0;
  d.interpolate_antialias = true;
  d.num_register_tokens = c.dino_registers;
  patch_embed = register_module("patch_embed", Dinov2(d));
  camera_token = register_parameter("camera_token", torch::zeros({1, 2, 1, C}));
  register_token = register_parameter("register_token", torch::zeros({1, 2, c.num_register_tokens, C}));
  frame_blocks = register_module("frame_blocks", torch::nn::ModuleList());
  global_blocks = register_module("global_blocks", torch::nn::ModuleList());
  for (int64_t j = 0; j < c.depth; ++j) {
    frame_blocks->push_back(Stream3rBlock(C, c.num_heads, c.mlp_hidden, true, 1e-5));
    global_blocks->push_back(Stream3rBlock(C, c.num_heads, c.mlp_hidden, true, 1e-5));
  }
  if (c.rel_pose) {
    rel_pose_token = register_parameter("rel_pose_token", torch::zeros({1, c.num_rel_pose_tokens, C}));
    prev_pose_proj = register_module("prev_pose_proj", Mlp(2 * C, c.prev_pose_proj_hidden, C));
  }
}

Stream3rCameraHeadImpl::Stream3rCameraHeadImpl(const Stream3rConfig& c) : config(c) {
  const int64_t D = 2 * c.embed_dim;
  trunk = register_module("trunk", torch::nn::ModuleList());
  for (int64_t l = 0; l < c.cam_trunk_depth; ++l) trunk->push_back(Stream3rBlock(D, c.cam_heads, c.cam_mlp_hidden, false, 1e-5));
  token_norm = register_module("token_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({D}).eps(1e-5)));
  trunk_norm = register_module("trunk_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({D}).eps(1e-5)));
  empty_pose_tokens = register_parameter("empty_pose_tokens", torch::zeros({1, 1, 9}));
  embed_pose = register_module("embed_pose", torch::nn::Linear(9, D));
  poseLN_modulation = register_module("poseLN_modulation", torch::nn::Sequential(torch::nn::SiLU(), torch::nn::Linear(D, 3 * D)));
  pose_branch = register_module("pose_branch", Mlp(D, c.pose_branch_hidden, 9));
  if (c.rel_pose) rel_pose_decoder = register_module("rel_pose_decoder", PoseMlpHead(D, c.rel_pose_decoder_hidden, 9));
}

std::vector<torch::Tensor> Stream3rCameraHeadImpl::forward(const torch::Tensor& tokens, const std::vector<KvPair>& cache,
                                                           std::vector<KvPair>* updated) {
  const int64_t B = tokens.size(0), S = tokens.size(1), L = config.cam_trunk_depth;
  const torch::Tensor pose_tokens = token_norm(tokens);
  const torch::Tensor normed = F::layer_norm(pose_tokens, F::LayerNormFuncOptions({pose_tokens.size(-1)}).eps(1e-6));
  std::vector<torch::Tensor> encodings;
  torch::Tensor pred;
  updated->assign(static_cast<size_t>(config.cam_iterations * L), KvPair());
  for (int64_t i = 0; i < config.cam_iterations; ++i) {
    const torch::Tensor cond = pred.defined() ? embed_pose(pred.detach()) : embed_pose(empty_pose_tokens.expand({B, S, 9}));
    const std::vector<torch::Tensor> mod = poseLN_modulation->forward(cond).chunk(3, -1);  // shift, scale, gate
    torch::Tensor x = mod[2] * (normed * (1 + mod[1]) + mod[0]) + pose_tokens;
    for (int64_t l = 0; l < L; ++l) {
      const size_t slot = static_cast<size_t>(i * L + l);
      const KvPair* c = cache.empty() ? nullptr : &cache[slot];
      x = trunk[static_cast<size_t>(l)]->as<Stream3rBlock>()->forward(x, torch::Tensor(), nullptr, 0, c, &(*updated)[slot]);
    }
    const torch::Tensor delta = pose_branch(trunk_norm(x));
    pred = pred.defined() ? pred + delta : delta;
    // Translation and quaternion linear, FoV relu.
    encodings.push_back(torch::cat({pred.narrow(-1, 0, 7), torch::relu(pred.narrow(-1, 7, 2))}, -1).select(1, 0));
  }
  return encodings;
}

Stream3rResidualUnitImpl::Stream3rResidualUnitImpl(int64_t f) {
  conv1 = register_module("conv1", Conv(f, f, 3, 1, 1));
  conv2 = register_module("conv2", Conv(f, f, 3, 1, 1));
}

torch::Tensor Stream3rResidualUnitImpl::forward(const torch::Tensor& x) {
  const torch::Tensor r = torch::relu(x);
  return conv2(torch::relu(conv1(r))) + r;
}

Stream3rFusionBlockImpl::Stream3rFusionBlockImpl(int64_t f, bool has_residual) {
  out_conv = register_module("out_conv", Conv(f, f, 1));
  if (has_residual) resConfUnit1 = register_module("resConfUnit1", Stream3rResidualUnit(f));
  resConfUnit2 = register_module("resConfUnit2", Stream3rResidualUnit(f));
}

torch::Tensor Stream3rFusionBlockImpl::forward(const torch::Tensor& x0, const torch::Tensor& x1, std::vector<int64_t> size) {
  torch::Tensor out = x0;
  if (x1.defined()) out = out + resConfUnit1(x1);
  out = resConfUnit2(out);
  if (size.empty()) size = {2 * out.size(2), 2 * out.size(3)};
  return out_conv(Resize(out, size[0], size[1]));
}

Stream3rScratchImpl::Stream3rScratchImpl(const std::vector<int64_t>& in, int64_t f, int64_t hidden, int64_t output_dim) {
  layer1_rn = register_module("layer1_rn", Conv(in[0], f, 3, 1, 1, false));
  layer2_rn = register_module("layer2_rn", Conv(in[1], f, 3, 1, 1, false));
  layer3_rn = register_module("layer3_rn", Conv(in[2], f, 3, 1, 1, false));
  layer4_rn = register_module("layer4_rn", Conv(in[3], f, 3, 1, 1, false));
  refinenet1 = register_module("refinenet1", Stream3rFusionBlock(f, true));
  refinenet2 = register_module("refinenet2", Stream3rFusionBlock(f, true));
  refinenet3 = register_module("refinenet3", Stream3rFusionBlock(f, true));
  refinenet4 = register_module("refinenet4", Stream3rFusionBlock(f, false));
  output_conv1 = register_module("output_conv1", Conv(f, f / 2, 3, 1, 1));
  output_conv2 = register_module("output_conv2", torch::nn::Sequential(Conv(f / 2, hidden, 3, 1, 1), torch::nn::ReLU(),
                                                                       Conv(hidden, output_dim, 1)));
}

Stream3rDptHeadImpl::Stream3rDptHeadImpl(const Stream3rConfig& c, int64_t output_dim) : config(c) {
  const int64_t D = 2 * c.embed_dim;
  const auto& oc = c.dpt_out_channels;
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({D}).eps(1e-5)));
  projects = register_module("projects", torch::nn::ModuleList());
  for (const int64_t o : oc) projects->push_back(Conv(D, o, 1));
  resize_layers = register_module("resize_layers", torch::nn::ModuleList());
  resize_layers->push_back(torch::nn::ConvTranspose2d(torch::nn::ConvTranspose2dOptions(oc[0], oc[0], 4).stride(4)));
  resize_layers->push_back(torch::nn::ConvTranspose2d(torch::nn::ConvTranspose2dOptions(oc[1], oc[1], 2).stride(2)));
  resize_layers->push_back(torch::nn::Identity());
  resize_layers->push_back(Conv(oc[3], oc[3], 3, 2, 1));
  scratch = register_module("scratch", Stream3rScratch(oc, c.dpt_features, c.dpt_hidden, output_dim));
}

torch::Tensor Stream3rDptHeadImpl::forward(const std::vector<torch::Tensor>& hooks, int64_t H, int64_t W) {
  const int64_t h = H / config.patch_size, w = W / config.patch_size;
  const double aspect = static_cast<double>(W) / static_cast<double>(H);
  std::vector<torch::Tensor> layers;
  for (size_t i = 0; i < 4; ++i) {
    torch::Tensor x = norm(hooks[i]);  // [B, h*w, D]
    x = x.permute({0, 2, 1}).reshape({x.size(0), x.size(2), h, w});
    x = projects[i]->as<torch::nn::Conv2d>()->forward(x);
    x = x + UvEmbedding(x.size(1), x.size(2), x.size(3), aspect, x.options());
    if (i == 0) {
      x = resize_layers[0]->as<torch::nn::ConvTranspose2d>()->forward(x);
    } else if (i == 1) {
      x = resize_layers[1]->as<torch::nn::ConvTranspose2d>()->forward(x);
    } else if (i == 3) {
      x = resize_layers[3]->as<torch::nn::Conv2d>()->forward(x);
    }
    layers.push_back(x);
  }
  auto& s = *scratch;
  const torch::Tensor l1 = s.layer1_rn(layers[0]), l2 = s.layer2_rn(layers[1]);
  const torch::Tensor l3 = s.layer3_rn(layers[2]), l4 = s.layer4_rn(layers[3]);
  torch::Tensor out = s.refinenet4->forward(l4, torch::Tensor(), {l3.size(2), l3.size(3)});
  out = s.refinenet3->forward(out, l3, {l2.size(2), l2.size(3)});
  out = s.refinenet2->forward(out, l2, {l1.size(2), l1.size(3)});
  out = s.refinenet1->forward(out, l1, {});
  out = s.output_conv1(out);
  out = Resize(out, h * config.patch_size, w * config.patch_size);
  out = out + UvEmbedding(out.size(1), out.size(2), out.size(3), aspect, out.options());
  return s.output_conv2->forward(out);
}

// ---------------------------------------------------------------------------------------------
// Model

Stream3rModelImpl::Stream3rModelImpl(const Stream3rConfig& c) : config(c) {
  SCAL3R_THROW_CHECK(c.Check()) << "invalid Stream3rConfig";
  aggregator = register_module("aggregator", Stream3rAggregator(c));
  camera_head = register_module("camera_head", Stream3rCameraHead(c));
  if (c.point_head) point_head = register_module("point_head", Stream3rDptHead(c, 4));
  if (c.depth_head) depth_head = register_module("depth_head", Stream3rDptHead(c, 2));
  image_mean = register_buffer("image_mean", torch::tensor({0.485f, 0.456f, 0.406f}).reshape({1, 3, 1, 1}));
  image_std = register_buffer("image_std", torch::tensor({0.229f, 0.224f, 0.225f}).reshape({1, 3, 1, 1}));
}

torch::Tensor Stream3rModelImpl::ExtrinsicFromPoseEncoding(const torch::Tensor& e) {
  const torch::Tensor q = e.narrow(-1, 3, 4);
  const torch::Tensor i = q.select(-1, 0), j = q.select(-1, 1), k = q.select(-1, 2), r = q.select(-1, 3);
  const torch::Tensor s = 2.0 / (q * q).sum(-1);
  const torch::Tensor R = torch::stack({1 - s * (j * j + k * k), s * (i * j - k * r), s * (i * k + j * r),
                                        s * (i * j + k * r), 1 - s * (i * i + k * k), s * (j * k - i * r),
                                        s * (i * k - j * r), s * (j * k + i * r), 1 - s * (i * i + j * j)},
                                       -1)
                              .reshape({e.size(0), 3, 3});
  return torch::cat({R, e.narrow(-1, 0, 3).unsqueeze(-1)}, -1);
}

torch::Tensor Stream3rModelImpl::IntrinsicFromPoseEncoding(const torch::Tensor& e, int64_t H, int64_t W) {
  const torch::Tensor fy = (static_cast<double>(H) / 2.0) / torch::tan(e.select(-1, 7) / 2.0);
  const torch::Tensor fx = (static_cast<double>(W) / 2.0) / torch::tan(e.select(-1, 8) / 2.0);
  torch::Tensor K = torch::zeros({e.size(0), 3, 3}, e.options());
  K.select(1, 0).select(1, 0).copy_(fx);
  K.select(1, 1).select(1, 1).copy_(fy);
  K.select(1, 0).select(1, 2).fill_(static_cast<double>(W) / 2.0);
  K.select(1, 1).select(1, 2).fill_(static_cast<double>(H) / 2.0);
  K.select(1, 2).select(1, 2).fill_(1.0);
  return K;
}

Stream3rFrameOutput Stream3rModelImpl::ForwardFrame(const torch::Tensor& image, const Stream3rCache& cache,
                                                    const std::vector<torch::Tensor>& reference_tokens,
                                                    bool record, bool compute_maps, Stream3rTimings* timings) {
  SCAL3R_THROW_CHECK(image.dim() == 4 && image.size(1) == 3) << "STream3R input must be [B, 3, H, W], got " << image.sizes();
  const int64_t B = image.size(0), H = image.size(2), W = image.size(3), p = config.patch_size;
  SCAL3R_THROW_CHECK(H % p == 0 && W % p == 0) << "STream3R input " << H << "x" << W << " is not a multiple of " << p;
  SCAL3R_THROW_CHECK(cache.empty() || static_cast<int64_t>(cache.aggregator.size()) == config.depth)
      << "cache holds " << cache.aggregator.size() << " layers, the model has " << config.depth;
  const int64_t h = H / p, w = W / p, R = config.num_register_tokens, C = config.embed_dim;
  const int64_t start = 1 + R, P = start + h * w;
  auto& agg = *aggregator;
  Stream3rFrameOutput out;
  Timer timer;

  // Tokens of the frame: [camera, registers, patches] (+ queries).
  const torch::Tensor normalised = (image - image_mean) / image_std;
  const Dinov2Output dino = agg.patch_embed->forward(normalised);
  const torch::Tensor patches = dino.tokens_norm.narrow(1, 1 + config.dino_registers, h * w);  // [B, h*w, C]
  if (record) out.dino_patch_tokens = patches;
  const int64_t slot = cache.empty() ? 0 : 1;  // anchor tokens for the first frame of a segment
  const torch::Tensor cam = agg.camera_token.select(1, slot).expand({B, 1, C});
  const torch::Tensor reg = agg.register_token.select(1, slot).expand({B, R, C});
  torch::Tensor tokens = torch::cat({cam, reg, patches}, 1);

  const int64_t n = config.rel_pose ? static_cast<int64_t>(reference_tokens.size()) : 0;
  torch::Tensor queries;
  if (n > 0) {
    const torch::Tensor feats = torch::stack(reference_tokens, 1).to(tokens.dtype());  // [B, n, 2C]
    std::vector<int64_t> base_index;
    for (int64_t k = 0; k < n; ++k) base_index.push_back(std::min(k, config.num_rel_pose_tokens - 1));
    const torch::Tensor base = agg.rel_pose_token.index_select(
        1, torch::tensor(base_index, torch::TensorOptions().dtype(torch::kLong).device(tokens.device())));
    queries = base + agg.prev_pose_proj->forward(feats);  // [B, n, C]
    tokens = torch::cat({tokens, queries}, 1);
    out.query_tokens_in = queries;
  } else {
    out.query_tokens_in = torch::zeros({B, 0, C}, tokens.options());
  }
  // RoPE positions: (row + 1, col + 1) for patches, (0, 0) for special and query tokens.
  const auto long_opts = torch::TensorOptions().dtype(torch::kLong).device(tokens.device());
  torch::Tensor pos = torch::zeros({P + n, 2}, long_opts);
  {
    const torch::Tensor rows = torch::arange(h, long_opts).reshape({h, 1}).expand({h, w}).reshape({-1}) + 1;
    const torch::Tensor cols = torch::arange(w, long_opts).reshape({1, w}).expand({h, w}).reshape({-1}) + 1;
    pos.narrow(0, start, h * w).copy_(torch::stack({rows, cols}, 1));
  }
  pos = pos.unsqueeze(0).expand({B, P + n, 2});

  std::set<int64_t> keep(config.dpt_layers.begin(), config.dpt_layers.end());
  keep.insert(config.depth - 1);
  std::map<int64_t, torch::Tensor> entries;
  out.cache.aggregator.resize(static_cast<size_t>(config.depth));
  for (int64_t j = 0; j < config.depth; ++j) {
    const size_t js = static_cast<size_t>(j);
    const torch::Tensor frame_out =
        agg.frame_blocks[js]->as<Stream3rBlock>()->forward(tokens, pos, &agg.rope, n, nullptr, nullptr);
    const KvPair* c = cache.empty() ? nullptr : &cache.aggregator[js];
    tokens = agg.global_blocks[js]->as<Stream3rBlock>()->forward(frame_out, pos, &agg.rope, n, c, &out.cache.aggregator[js]);
    torch::Tensor entry = torch::cat({frame_out, tokens}, -1);  // [B, P + n, 2C]
    if (j == config.depth - 1 && n > 0) {
      // The assembled queries are added to both halves at the query positions.
      entry = torch::cat({entry.narrow(1, 0, P), entry.narrow(1, P, n) + torch::cat({queries, queries}, -1)}, 1);
    }
    if (record) out.aggregator_outputs.push_back(entry);
    if (keep.count(j)) entries[j] = entry;
  }
  out.cache.num_frames = cache.num_frames + 1;
  const torch::Tensor& last = entries.at(config.depth - 1);
  out.camera_token = last.select(1, 0);  // [B, 2C]
  if (timings) timings->aggregator_s += timer.ElapsedSeconds();
  timer.Restart();

  // Camera head (float32) and the relative-pose decoder.
  out.pose_enc_iters = camera_head->forward(last.narrow(1, 0, 1).to(torch::kFloat32), cache.camera, &out.cache.camera);
  out.pose_enc = out.pose_enc_iters.back();
  out.extrinsic = ExtrinsicFromPoseEncoding(out.pose_enc);
  out.intrinsic = IntrinsicFromPoseEncoding(out.pose_enc, H, W);
  if (n > 0) {
    out.query_tokens_out = last.narrow(1, P, n);
    out.rel_pose_raw9 = camera_head->rel_pose_decoder(out.query_tokens_out.to(torch::kFloat32));
    out.relative_poses = PoseFromRaw9(out.rel_pose_raw9);
  } else {
    const auto f32 = tokens.options().dtype(torch::kFloat32);
    out.query_tokens_out = torch::zeros({B, 0, 2 * C}, f32);
    out.rel_pose_raw9 = torch::zeros({B, 0, 9}, f32);
    out.relative_poses = torch::zeros({B, 0, 4, 4}, f32);
  }
  if (timings) timings->camera_head_s += timer.ElapsedSeconds();
  timer.Restart();

  // DPT heads on the patch tokens of the hook layers.
  if (compute_maps) {
    std::vector<torch::Tensor> hooks;
    for (const int64_t l : config.dpt_layers) hooks.push_back(entries.at(l).narrow(1, start, h * w).to(torch::kFloat32));
    if (!point_head.is_empty()) {
      const torch::Tensor m = point_head->forward(hooks, H, W).permute({0, 2, 3, 1});  // [B, H, W, 4]
      const torch::Tensor y = m.narrow(-1, 0, 3);
      out.world_points = torch::sign(y) * torch::expm1(y.abs());
      out.world_points_conf = 1 + torch::exp(m.select(-1, 3));
    }
    if (!depth_head.is_empty()) {
      const torch::Tensor m = depth_head->forward(hooks, H, W).permute({0, 2, 3, 1});  // [B, H, W, 2]
      out.depth = torch::exp(m.narrow(-1, 0, 1));
      out.depth_conf = 1 + torch::exp(m.select(-1, 1));
    }
  }
  if (timings) timings->dpt_s += timer.ElapsedSeconds();
  return out;
}

}  // namespace nn
}  // namespace scal3r
