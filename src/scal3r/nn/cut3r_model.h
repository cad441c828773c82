// The CUT3R streaming reconstruction model with Scal3R's relative-pose queries
// (specs: ../shared/docs/reference/cut3r.md, scal3r-cut3r.md section 1).
//
// Module and parameter names are the Python attribute names, so the model's named_parameters()
// are exactly the checkpoint's state-dict keys. Hyperparameters come from the checkpoint's model
// string (Cut3rConfig::FromModelString) and its tensor shapes (Cut3rConfig::InferFromShapes).
#pragma once

#include <map>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "scal3r/nn/dpt_head.h"
#include "scal3r/nn/layers.h"

namespace scal3r {
namespace nn {

struct Cut3rConfig {
  int64_t patch_size = 16;
  int64_t enc_embed_dim = 768;
  int64_t enc_depth = 12;
  int64_t enc_num_heads = 12;
  int64_t enc_mlp_hidden = 0;  // 0: 4 x dim (mlp_ratio)
  int64_t dec_embed_dim = 512;
  int64_t dec_depth = 8;
  int64_t dec_num_heads = 16;
  int64_t dec_mlp_hidden = 0;
  int64_t state_size = 324;
  int64_t state_dec_num_heads = 16;
  int64_t local_mem_size = 256;
  int64_t ray_enc_depth = 2;
  int64_t mlp_ratio = 4;
  double rope_base = 100.0;
  std::string head_type = "linear";  // "linear" or "dpt"
  bool rgb_head = false;
  bool pose_head = false;
  bool relative_pose = false;  // output_mode contains "relative_pose" (Scal3R)
  int64_t num_prompt_tokens = 1;
  bool use_mask_attention = true;
  bool prev_pose_proj_mlp = true;  // MLP (fc1/fc2) or a single Linear
  int64_t prev_pose_proj_hidden = 0;
  int64_t pose_head_hidden = 0;
  int64_t relative_pose_head_hidden = 0;
  int64_t linear_head_hidden = 0;
  int64_t final_transform_depth = 2;
  // DPT adapter widths (the reference hard-codes 96/192/384/768, 256, 128, 128).
  std::vector<int64_t> dpt_layer_dims = {96, 192, 384, 768};
  int64_t dpt_feature_dim = 256;
  int64_t dpt_head_dim = 128;
  int64_t dpt_last_dim = 128;

  // The constructor defaults of ARCroco3DStereoConfig / CrocoConfig overridden by the keyword
  // arguments of `model_string`. Throws scal3r::Error for unsupported settings (output modes
  // other than 'exp', state_pe other than '2d', position embeddings other than RoPE).
  static Cut3rConfig FromModelString(const std::string& model_string);
  // Widths that the model string does not carry, from the checkpoint's tensor shapes.
  void InferFromShapes(const std::map<std::string, std::vector<int64_t>>& shapes);

  int64_t EncMlpHidden() const { return enc_mlp_hidden > 0 ? enc_mlp_hidden : mlp_ratio * enc_embed_dim; }
  int64_t DecMlpHidden() const { return dec_mlp_hidden > 0 ? dec_mlp_hidden : mlp_ratio * dec_embed_dim; }
  // State positions lie on a grid of this width: int(sqrt(S)), made even.
  int64_t StateGridWidth() const;
};

// The pose memory ("pose_retriever"): learned slots read and written with decoder blocks.
class PoseRetrieverImpl : public torch::nn::Module {
 public:
  PoseRetrieverImpl(int64_t enc_dim, int64_t dim, int64_t num_slots, int64_t num_heads,
                    int64_t mlp_ratio);
  // g: [B, 1, Ce] mean image token; mem: [B, S, 2D] -> camera token [B, 1, D].
  torch::Tensor Inquire(const torch::Tensor& g, const torch::Tensor& mem);
  // -> new memory [B, S, 2D] written with (proj_q(g), camera token [B, 1, D]).
  torch::Tensor UpdateMemory(const torch::Tensor& mem, const torch::Tensor& g,
                             const torch::Tensor& camera_token);
  torch::Tensor mem, masked_token;
  torch::nn::Linear proj_q{nullptr};
  torch::nn::ModuleList write_blocks{nullptr}, read_blocks{nullptr};
};
TORCH_MODULE(PoseRetriever);

// A module holding one MLP as "mlp" (pose heads).
class PoseMlpHeadImpl : public torch::nn::Module {
 public:
  PoseMlpHeadImpl(int64_t in, int64_t hidden, int64_t out);
  torch::Tensor forward(const torch::Tensor& x) { return mlp(x); }
  Mlp mlp{nullptr};
};
TORCH_MODULE(PoseMlpHead);

struct HeadOutput {
  torch::Tensor pts3d_in_self_view;   // [B, H, W, 3] float32, current camera frame
  torch::Tensor conf_self;            // [B, H, W] >= 1
  torch::Tensor pts3d_in_other_view;  // [B, H, W, 3] world (first frame) coordinates
  torch::Tensor conf;                 // [B, H, W] >= 1
  torch::Tensor rgb;                  // [B, H, W, 3] in (-1, 1); undefined without rgb head
  torch::Tensor camera_pose;          // [B, 7] [tx, ty, tz, qw, qx, qy, qz], camera-to-world
  torch::Tensor pose_raw7;            // [B, 7] pose MLP output
};

// "downstream_head": DPTPts3dPose (dpt_self, dpt_cross, dpt_rgb) or LinearPts3dPose (proj,
// cross_proj, rgb_proj), with final_transform, pose_head and (Scal3R) relative_pose_head.
class Cut3rHeadImpl : public torch::nn::Module {
 public:
  explicit Cut3rHeadImpl(const Cut3rConfig& config);
  // hooks: [F [B,N,Ce], x_a [B,N,D], x_b [B,N,D], x_last [B,1+N,D]]; pos: patch positions.
  HeadOutput forward(const std::vector<torch::Tensor>& hooks, const torch::Tensor& pos,
                     int64_t height, int64_t width);
  Cut3rConfig config;
  DptAdapter dpt_self{nullptr}, dpt_cross{nullptr}, dpt_rgb{nullptr};
  Mlp proj{nullptr}, rgb_proj{nullptr}, cross_proj{nullptr};
  torch::nn::ModuleList final_transform{nullptr};
  PoseMlpHead pose_head{nullptr}, relative_pose_head{nullptr};
  RopeOptions rope;
};
TORCH_MODULE(Cut3rHead);

// Everything the model computes for one frame.
struct Cut3rFrameOutput {
  HeadOutput head;
  torch::Tensor camera_token_in;   // [B, D] token entering the decoder
  torch::Tensor camera_token;      // [B, D] final camera token (layer L after dec_norm)
  torch::Tensor query_tokens;      // [B, K, D] decoder-input relative-pose queries
  torch::Tensor rel_pose_head_in;  // [B, K, D]
  torch::Tensor rel_pose_raw9;     // [B, K, 9] t = [0:3], 6-D rotation rows a = [3:6], b = [6:9]
  torch::Tensor relative_poses;    // [B, K, 4, 4] cur_from_ref = inv(c2w_cur) c2w_ref
  torch::Tensor new_state;         // [B, S, D] normalised final state
  torch::Tensor new_mem;           // [B, M, 2D]
  // Intermediates (record_intermediates): encoder tokens [B, N, Ce], patch positions [B, N, 2],
  // image stream after each decoder layer [B, 1+N+K, D] (last one normalised), state stream
  // after each layer [B, S, D] (last one normalised).
  torch::Tensor enc_tokens, patch_pos;
  std::vector<torch::Tensor> dec_img, dec_state;
  // Cut3rForwardOptions::state_attention: per state token the mean pre-softmax logit of the state
  // decoder's cross-attention over its layers, heads and the 1+N image keys (the K queries are
  // not keys) [B, S] float32; with record_intermediates also every layer's logits
  // [B, Hs, S, 1+N].
  torch::Tensor state_attention;
  std::vector<torch::Tensor> state_cross_logits;
  // Cut3rStream with the TTT3R rule (state_update.h): the per-token weight w [B, S] (ones on the
  // first view, where the rule does not apply) and, from the second view on, its signal [B, S]:
  // attn the mean logit, delta 1 - cos (w = sigmoid(signal [* scale] + bias)).
  torch::Tensor ttt3r_weight, ttt3r_signal;
};

// Wall-clock seconds spent in each part of ForwardFrame (CPU timing; on CUDA, kernels are
// asynchronous and the split is only indicative).
struct Cut3rTimings {
  double encoder_s = 0.0;
  double decoder_s = 0.0;  // queries, both decoders, pose memory read and write
  double head_s = 0.0;     // DPT / linear heads, pose heads
};

struct Cut3rForwardOptions {
  bool record_intermediates = false;  // fill the intermediates of Cut3rFrameOutput
  bool state_attention = false;       // fill Cut3rFrameOutput::state_attention (TTT3R)
  Cut3rTimings* timings = nullptr;    // if set, the wall-clock split of the frame
};

class Cut3rModelImpl : public torch::nn::Module {
 public:
  explicit Cut3rModelImpl(const Cut3rConfig& config);

  // image: [B, 3, H, W] in [-1, 1], H and W multiples of the patch size ->
  // tokens [B, N, Ce] (after enc_norm) and positions [B, N, 2] int64 (row, col).
  std::pair<torch::Tensor, torch::Tensor> Encode(const torch::Tensor& image);
  // Initial state [1, S, D], state positions [1, S, 2], initial memory [1, M, 2D].
  torch::Tensor InitialState();
  torch::Tensor StatePositions();
  // One frame: camera token from `pose_token` (use_pose_token) or the memory, K queries from the
  // references' camera tokens (reference_tokens[k]: [B, D], k = 0 first), decoder, heads.
  Cut3rFrameOutput ForwardFrame(const torch::Tensor& image, const torch::Tensor& state,
                                const torch::Tensor& mem, bool use_pose_token,
                                const std::vector<torch::Tensor>& reference_tokens,
                                const Cut3rForwardOptions& options = {});
  // cur_from_ref 4x4 poses from raw head outputs [B, K, 9] (row-wise Gram-Schmidt).
  static torch::Tensor RelativePosesFromRaw(const torch::Tensor& raw9);

  // RoPE semantics for negative positions (camera token, queries) in every attention.
  void SetRopeIdentityForNegative(bool identity);

  Cut3rConfig config;
  RopeOptions rope;
  // Training: with autograd on, run the decoder's backbone rows without a graph and the query
  // rows separately (nothing reads them, so the values are the same); backward then stores the K
  // query rows per layer instead of every image token. Needs masked (query-only) attention.
  bool query_rows_only_graph = false;
  torch::Tensor pose_token, masked_img_token, masked_ray_map_token, relative_pose_token;
  PatchEmbed patch_embed{nullptr}, patch_embed_ray_map{nullptr};
  torch::nn::ModuleList enc_blocks{nullptr}, enc_blocks_ray_map{nullptr};
  torch::nn::LayerNorm enc_norm{nullptr}, enc_norm_ray_map{nullptr};
  torch::nn::Embedding register_tokens{nullptr};
  torch::nn::Linear decoder_embed_state{nullptr}, decoder_embed{nullptr};
  torch::nn::ModuleList dec_blocks_state{nullptr}, dec_blocks{nullptr};
  torch::nn::LayerNorm dec_norm_state{nullptr}, dec_norm{nullptr};
  PoseRetriever pose_retriever{nullptr};
  Cut3rHead downstream_head{nullptr};
  Mlp prev_pose_proj_mlp{nullptr};
  torch::nn::Linear prev_pose_proj_linear{nullptr};
};
TORCH_MODULE(Cut3rModel);

}  // namespace nn
}  // namespace scal3r
