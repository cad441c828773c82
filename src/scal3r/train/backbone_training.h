// Training a CUT3R backbone from scratch (../shared/docs/reference/cut3r-training.md): the
// reference's initialisation (section 4.1), the trainable set (everything the image-only objective
// reaches, optionally without the encoder as the later stages freeze it), the training forward
// (views decoded recurrently with gradients through the state and the pose memory: full BPTT,
// no TBPTT chunks, which the reference only needs beyond ~16 views), the loss targets from a
// TartanAir batch, and the depth metrics of the self point maps for validation.
#pragma once

#include <string>
#include <vector>

#include <torch/torch.h>

#include "scal3r/nn/cut3r_model.h"
#include "scal3r/train/cut3r_loss.h"
#include "scal3r/train/relpose_loss.h"

namespace scal3r {
namespace train {

using NamedTensors = std::vector<std::pair<std::string, torch::Tensor>>;

// CroCo's initialize_weights as the reference applies it to a model built from scratch: xavier-
// uniform weights and zero biases for every Linear of the encoder, decoder_embed and dec_blocks;
// xavier-uniform on the flattened weight of the image patch-embed conv; LayerNorms 1 / 0;
// register_tokens N(0, 1); pose_token and the masked tokens N(0, 0.02^2); the pose memory's slots
// and masked token N(0, 0.2^2); everything else keeps PyTorch's defaults (which libtorch's modules
// share). Uses torch's global generator: seed it first.
void InitializeFromScratch(nn::Cut3rModel& model);

// The tensors the image-only CUT3R objective trains, by state-dict name: all but the ray-map branch
// (patch_embed_ray_map, enc_blocks_ray_map, enc_norm_ray_map, masked_ray_map_token: image-only
// training never reaches them) and Scal3R's relative-pose tensors; with `freeze_encoder` also
// without the image encoder (patch_embed, enc_blocks, enc_norm, masked_img_token), as the
// reference's freeze='encoder'. Sets requires_grad accordingly on every parameter.
NamedTensors SetBackboneTrainable(nn::Cut3rModel& model, bool freeze_encoder);

// Views decoded in order from the initial state (view 0 with the pose token), each view's new state
// and memory feeding the next with their graphs. images[i]: [B, 3, H, W] in [-1, 1].
std::vector<BackbonePrediction> BackboneTrainingForward(nn::Cut3rModel& model, const std::vector<torch::Tensor>& images);

// The loss targets of a batch: per view the GT points, masks and poses with the input image.
std::vector<BackboneTarget> MakeBackboneTargets(const std::vector<torch::Tensor>& images,
                                                const std::vector<ViewTarget>& targets);

// Depth of the self point maps (their z) against the GT depth (z of the GT points in each camera)
// on valid pixels, after one median scale per frame (median GT / median prediction), as monocular
// depth is scored: AbsRel = mean |d - d*| / d*, delta1 = share of max(d/d*, d*/d) < 1.25, averaged
// over pixels of all frames. Predicted depths below 1e-6 count as 1e-6. The baseline is the same
// score of a flat prediction (one depth for the whole frame, i.e. the GT median everywhere): what a
// model that learnt no geometry gets.
struct DepthMetrics {
  double abs_rel = 0.0;
  double delta1 = 0.0;
  double flat_abs_rel = 0.0, flat_delta1 = 0.0;
  int64_t frames = 0;  // frames with valid pixels
};
DepthMetrics EvaluateDepth(const std::vector<BackboneTarget>& targets, const std::vector<BackbonePrediction>& predictions);

// Named model strings for training from scratch (what the architecture sweep measured), or the
// argument unchanged when it is a model string already. Throws scal3r::Error naming unknown presets.
std::string BackboneModelString(const std::string& preset_or_model_string);
std::vector<std::string> BackbonePresetNames();

}  // namespace train
}  // namespace scal3r
