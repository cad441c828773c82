// The STream3R streaming reconstruction model (a VGGT-style aggregator with a causal KV cache,
// an iterative camera head and two DPT heads) with Scal3R's relative-pose queries
// (spec: ../shared/docs/reference/stream3r.md sections 1-2).
//
// Module and parameter names are the Python attribute names, so named_parameters() are exactly
// the checkpoint's state-dict keys. Widths and depths come from the checkpoint's tensor shapes
// (Stream3rConfig::InferFromShapes); what shapes cannot tell (head counts, DPT hook layers, RoPE
// frequency, refinement iterations) from a config file or the full-size defaults.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/nn/cut3r_model.h"
#include "scal3r/nn/layers.h"
#include "scal3r/nn/loop_descriptor.h"

namespace scal3r {
namespace nn {

struct Stream3rConfig {
  int64_t patch_size = 14;
  int64_t embed_dim = 1024;  // aggregator width C (the camera head works on 2C)
  // DINOv2 patch embedding.
  int64_t dino_depth = 24;
  int64_t dino_heads = 16;
  int64_t dino_mlp_hidden = 4096;
  int64_t dino_registers = 4;
  int64_t dino_pos_grid = 37;
  // Aggregator: `depth` frame blocks alternating with `depth` global blocks.
  int64_t depth = 24;
  int64_t num_heads = 16;
  int64_t mlp_hidden = 4096;
  int64_t num_register_tokens = 4;
  double rope_freq = 100.0;
  // Camera head.
  int64_t cam_trunk_depth = 4;
  int64_t cam_heads = 16;
  int64_t cam_mlp_hidden = 8192;
  int64_t cam_iterations = 4;
  int64_t pose_branch_hidden = 1024;
  // DPT heads.
  std::vector<int64_t> dpt_layers = {4, 11, 17, 23};
  int64_t dpt_features = 256;
  std::vector<int64_t> dpt_out_channels = {256, 512, 1024, 1024};
  int64_t dpt_hidden = 32;  // output_conv2's hidden width
  bool point_head = true;
  bool depth_head = true;
  // Scal3R.
  bool rel_pose = false;  // use_rel_pose_prompt
  int64_t num_rel_pose_tokens = 1;
  int64_t max_ref_frames = 4;
  int64_t prev_pose_proj_hidden = 4096;
  int64_t rel_pose_decoder_hidden = 8192;

  // Keys of a config.json ("model" level or top level, the names of the fixtures and manifests):
  // patch_size, embed_dim, dino_depth, dino_heads, dino_mlp_ratio, agg_depth, agg_heads,
  // agg_mlp_ratio, num_register_tokens, rope_freq, cam_trunk_depth, cam_heads, cam_mlp_ratio,
  // cam_iterations, dpt_features, dpt_out_channels, dpt_layers, aa_order (only ["frame",
  // "global"]), aa_block_size (only 1), use_rel_pose_prompt, num_rel_pose_tokens,
  // max_ref_frames. Unknown keys are ignored; a value of the wrong type throws naming the key.
  // Shapes (InferFromShapes) override the widths and depths when weights are loaded.
  void ApplyJson(const nlohmann::json& json);
  // Widths, depths, register counts and the Scal3R parts from the state dict's shapes.
  void InferFromShapes(const std::map<std::string, std::vector<int64_t>>& shapes);
  bool Check() const;
  int64_t TokensPerFrame(int64_t height, int64_t width) const {
    return 1 + num_register_tokens + (height / patch_size) * (width / patch_size);
  }
};

// Keys [B, H, N, D] (after qk-norm and RoPE) and values of N cached tokens.
// k and v may be the leading part (along tokens) of larger buffers k_buf / v_buf [B, H, capacity,
// D]: a frame appended to a cache then writes into the spare capacity instead of copying the whole
// cache (capacity grows by 25 % when it runs out). Appending never changes the first N tokens, so
// every view of an earlier cache stays valid; a discarded step's cache may see later writes.
struct KvPair {
  torch::Tensor k, v;
  torch::Tensor k_buf, v_buf;
};

// Attention with optional per-head qk LayerNorm ("q_norm", "k_norm"), 2-D RoPE, a KV cache
// prefix and query-only tokens.
class Stream3rAttentionImpl : public torch::nn::Module {
 public:
  Stream3rAttentionImpl(int64_t dim, int64_t num_heads, bool qk_norm);
  // x: [B, N, C]; pos: [B, N, 2] int64 or undefined (no RoPE). The last `num_query_only` tokens
  // are not keys/values. cache: keys/values attended before this call's own (may be null). The
  // keys/values that the cache holds after this call (cache ++ own backbone tokens) go to
  // *updated when it is not null.
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& pos, const RopeOptions* rope,
                        int64_t num_query_only, const KvPair* cache, KvPair* updated);
  torch::nn::Linear qkv{nullptr}, proj{nullptr};
  torch::nn::LayerNorm q_norm{nullptr}, k_norm{nullptr};
  int64_t num_heads;
};
TORCH_MODULE(Stream3rAttention);

// Pre-norm block with LayerScale: x + ls1 attn(norm1 x), then x + ls2 mlp(norm2 x).
class Stream3rBlockImpl : public torch::nn::Module {
 public:
  Stream3rBlockImpl(int64_t dim, int64_t num_heads, int64_t mlp_hidden, bool qk_norm, double ln_eps);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& pos, const RopeOptions* rope,
                        int64_t num_query_only, const KvPair* cache, KvPair* updated);
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  Stream3rAttention attn{nullptr};
  LayerScale ls1{nullptr}, ls2{nullptr};
  Mlp mlp{nullptr};
};
TORCH_MODULE(Stream3rBlock);

// The streaming caches: one KV pair per global block, one per (iteration, trunk layer) of the
// camera head (index iteration * trunk_depth + layer). Empty = the next frame is an anchor.
struct Stream3rCache {
  std::vector<KvPair> aggregator;
  std::vector<KvPair> camera;
  int64_t num_frames = 0;
  bool empty() const { return num_frames == 0; }
  // Anchor frame + the last `window` frames (tokens_per_frame aggregator tokens, one camera-head
  // token per frame); no-op while the cache holds at most window + 1 frames.
  Stream3rCache Trimmed(int64_t window, int64_t tokens_per_frame) const;
  int64_t Bytes() const;  // allocated (buffers with their spare capacity)
};

class Stream3rAggregatorImpl : public torch::nn::Module {
 public:
  explicit Stream3rAggregatorImpl(const Stream3rConfig& config);
  Stream3rConfig config;
  RopeOptions rope;
  Dinov2 patch_embed{nullptr};
  torch::Tensor camera_token, register_token, rel_pose_token;  // [1,2,1,C], [1,2,R,C], [1,n,C]
  torch::nn::ModuleList frame_blocks{nullptr}, global_blocks{nullptr};
  Mlp prev_pose_proj{nullptr};
};
TORCH_MODULE(Stream3rAggregator);

class Stream3rCameraHeadImpl : public torch::nn::Module {
 public:
  explicit Stream3rCameraHeadImpl(const Stream3rConfig& config);
  // pose_tokens: [B, 1, 2C] (token 0 of the last aggregator output). cache: the camera-head part
  // (may be empty), updated: the new one. -> activated encodings [B, 9] of every iteration.
  std::vector<torch::Tensor> forward(const torch::Tensor& pose_tokens, const std::vector<KvPair>& cache,
                                     std::vector<KvPair>* updated);
  Stream3rConfig config;
  torch::nn::ModuleList trunk{nullptr};
  torch::nn::LayerNorm token_norm{nullptr}, trunk_norm{nullptr};
  torch::Tensor empty_pose_tokens;
  torch::nn::Linear embed_pose{nullptr};
  torch::nn::Sequential poseLN_modulation{nullptr};
  Mlp pose_branch{nullptr};
  PoseMlpHead rel_pose_decoder{nullptr};
};
TORCH_MODULE(Stream3rCameraHead);

// VGGT's residual conv unit. Its ReLUs are in place, so the skip adds relu(x):
// relu(x) + conv2(relu(conv1(relu(x)))) (stream3r.md 1.11, the parity trap).
class Stream3rResidualUnitImpl : public torch::nn::Module {
 public:
  explicit Stream3rResidualUnitImpl(int64_t features);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
};
TORCH_MODULE(Stream3rResidualUnit);

// out_conv(resize(rcu2(x0 [+ rcu1(x1)]))), bilinear with align_corners; refinenet4 has no rcu1.
class Stream3rFusionBlockImpl : public torch::nn::Module {
 public:
  Stream3rFusionBlockImpl(int64_t features, bool has_residual);
  // size: output size {h, w}; empty = twice the input.
  torch::Tensor forward(const torch::Tensor& x0, const torch::Tensor& x1, std::vector<int64_t> size);
  torch::nn::Conv2d out_conv{nullptr};
  Stream3rResidualUnit resConfUnit1{nullptr}, resConfUnit2{nullptr};
};
TORCH_MODULE(Stream3rFusionBlock);

class Stream3rScratchImpl : public torch::nn::Module {
 public:
  Stream3rScratchImpl(const std::vector<int64_t>& in_channels, int64_t features, int64_t hidden,
                      int64_t output_dim);
  torch::nn::Conv2d layer1_rn{nullptr}, layer2_rn{nullptr}, layer3_rn{nullptr}, layer4_rn{nullptr};
  Stream3rFusionBlock refinenet1{nullptr}, refinenet2{nullptr}, refinenet3{nullptr}, refinenet4{nullptr};
  torch::nn::Conv2d output_conv1{nullptr};
  torch::nn::Sequential output_conv2{nullptr};
};
TORCH_MODULE(Stream3rScratch);

// VGGT's DPT head: "norm", "projects", "resize_layers", "scratch".
class Stream3rDptHeadImpl : public torch::nn::Module {
 public:
  Stream3rDptHeadImpl(const Stream3rConfig& config, int64_t output_dim);
  // hooks: patch tokens [B, h*w, 2C] of the hook layers -> raw map [B, output_dim, H, W].
  torch::Tensor forward(const std::vector<torch::Tensor>& hooks, int64_t height, int64_t width);
  Stream3rConfig config;
  torch::nn::LayerNorm norm{nullptr};
  torch::nn::ModuleList projects{nullptr}, resize_layers{nullptr};
  Stream3rScratch scratch{nullptr};
};
TORCH_MODULE(Stream3rDptHead);

struct Stream3rFrameOutput {
  torch::Tensor pose_enc;                   // [B, 9] t, quaternion xyzw, FoV h, FoV w
  std::vector<torch::Tensor> pose_enc_iters;  // each [B, 9]
  torch::Tensor extrinsic;                  // [B, 3, 4] camera-from-world (segment world)
  torch::Tensor intrinsic;                  // [B, 3, 3]
  torch::Tensor world_points, world_points_conf;  // [B, H, W, 3], [B, H, W]
  torch::Tensor depth, depth_conf;                // [B, H, W, 1], [B, H, W]
  torch::Tensor camera_token;               // [B, 2C] reference feature this frame leaves
  torch::Tensor query_tokens_in;            // [B, K, C]
  torch::Tensor query_tokens_out;           // [B, K, 2C] decoder input
  torch::Tensor rel_pose_raw9;              // [B, K, 9]
  torch::Tensor relative_poses;             // [B, K, 4, 4] cur_from_ref, rows of R = Gram-Schmidt x, y, z
  Stream3rCache cache;                      // the caches with this frame appended
  // Intermediates (record): DINOv2 patch tokens [B, h*w, C]; every aggregator output [B, P', 2C].
  torch::Tensor dino_patch_tokens;
  std::vector<torch::Tensor> aggregator_outputs;
};

struct Stream3rTimings {
  double aggregator_s = 0.0;
  double camera_head_s = 0.0;
  double dpt_s = 0.0;
};

class Stream3rModelImpl : public torch::nn::Module {
 public:
  explicit Stream3rModelImpl(const Stream3rConfig& config);
  // image: [B, 3, H, W] in [0, 1], H and W multiples of 14. cache: the caches before this frame
  // (empty: anchor tokens). reference_tokens: camera tokens ([B, 2C]) of the references, k = 0
  // first; ignored (no queries) when the model has no relative-pose prompt.
  Stream3rFrameOutput ForwardFrame(const torch::Tensor& image, const Stream3rCache& cache,
                                   const std::vector<torch::Tensor>& reference_tokens,
                                   bool record_intermediates = false, bool compute_maps = true,
                                   Stream3rTimings* timings = nullptr);
  // [B, 9] pose encodings -> extrinsics [B, 3, 4] (R from the unnormalised quaternion).
  static torch::Tensor ExtrinsicFromPoseEncoding(const torch::Tensor& pose_enc);
  static torch::Tensor IntrinsicFromPoseEncoding(const torch::Tensor& pose_enc, int64_t height, int64_t width);

  Stream3rConfig config;
  Stream3rAggregator aggregator{nullptr};
  Stream3rCameraHead camera_head{nullptr};
  Stream3rDptHead point_head{nullptr}, depth_head{nullptr};
  torch::Tensor image_mean, image_std;  // [1, 3, 1, 1] buffers, not in the state dict
};
TORCH_MODULE(Stream3rModel);

}  // namespace nn
}  // namespace scal3r
