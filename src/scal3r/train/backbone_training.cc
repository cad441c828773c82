#include "scal3r/train/backbone_training.h"

#include <cmath>
#include <map>

#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace train {
namespace {

void XavierLinears(torch::nn::Module& module) {
  for (auto& m : module.modules(/*include_self=*/true)) {
    if (auto* linear = m->as<torch::nn::Linear>()) {
      torch::nn::init::xavier_uniform_(linear->weight);
      if (linear->bias.defined()) torch::nn::init::zeros_(linear->bias);
    } else if (auto* norm = m->as<torch::nn::LayerNorm>()) {
      torch::nn::init::ones_(norm->weight);
      torch::nn::init::zeros_(norm->bias);
    }
  }
}

bool IsRayMapBranch(const std::string& name) {
  return StartsWith(name, "patch_embed_ray_map.") || StartsWith(name, "enc_blocks_ray_map.") ||
         StartsWith(name, "enc_norm_ray_map.") || name == "masked_ray_map_token";
}

bool IsRelativePose(const std::string& name) {
  return name == "relative_pose_token" || StartsWith(name, "prev_pose_proj.") ||
         StartsWith(name, "downstream_head.relative_pose_head.");
}

bool IsImageEncoder(const std::string& name) {
  return StartsWith(name, "patch_embed.") || StartsWith(name, "enc_blocks.") || StartsWith(name, "enc_norm.") ||
         name == "masked_img_token";
}

// Median of a 1-D float tensor (the lower middle element for an even count, as torch.median).
torch::Tensor Median(const torch::Tensor& x) { return x.median(); }

// The presets: CUT3R model strings with linear heads, no RGB head and no ray-map encoder.
std::string PresetString(int64_t width, int64_t depth, int64_t heads, int64_t state, int64_t mem, int64_t patch) {
  return "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=" + std::to_string(state) +
         ", state_pe='2d', pos_embed='RoPE100', rgb_head=False, pose_head=True, head_type='linear', "
         "output_mode='pts3d+pose', depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, inf), "
         "pose_mode=('exp', -inf, inf), enc_embed_dim=" + std::to_string(width) +
         ", enc_depth=" + std::to_string(depth) + ", enc_num_heads=" + std::to_string(heads) +
         ", dec_embed_dim=" + std::to_string(width) + ", dec_depth=" + std::to_string(depth) +
         ", dec_num_heads=" + std::to_string(heads) + ", state_dec_num_heads=" + std::to_string(heads) +
         ", local_mem_size=" + std::to_string(mem) + ", ray_enc_depth=0, patch_size=" + std::to_string(patch) +
         ", landscape_only=False))";
}

const std::map<std::string, std::string>& Presets() {
  static const std::map<std::string, std::string> presets = {
      {"w96-d4-p8", PresetString(96, 4, 4, 64, 64, 8)},
      {"w128-d4-p8", PresetString(128, 4, 4, 64, 64, 8)},
      {"w128-d4-p16", PresetString(128, 4, 4, 64, 64, 16)},
      {"w128-d6-p8", PresetString(128, 6, 4, 64, 64, 8)},
      {"w192-d6-p16", PresetString(192, 6, 6, 96, 64, 16)},
  };
  return presets;
}

}  // namespace

void InitializeFromScratch(nn::Cut3rModel& model) {
  torch::NoGradGuard no_grad;
  for (auto& block : *model->enc_blocks) XavierLinears(*block);
  XavierLinears(*model->enc_norm);
  XavierLinears(*model->decoder_embed);
  for (auto& block : *model->dec_blocks) XavierLinears(*block);
  XavierLinears(*model->dec_norm);
  // The image patch embed: xavier on the [out, in * p * p] view of the conv weight.
  torch::Tensor& w = model->patch_embed->proj->weight;
  const double fan_in = static_cast<double>(w.size(1) * w.size(2) * w.size(3)), fan_out = static_cast<double>(w.size(0));
  const double bound = std::sqrt(6.0 / (fan_in + fan_out));
  w.uniform_(-bound, bound);
  if (model->patch_embed->proj->bias.defined()) model->patch_embed->proj->bias.zero_();
  model->register_tokens->weight.normal_(0.0, 1.0);
  model->pose_token.normal_(0.0, 0.02);
  model->masked_img_token.normal_(0.0, 0.02);
  model->masked_ray_map_token.normal_(0.0, 0.02);
  model->pose_retriever->mem.normal_(0.0, 0.2);
  model->pose_retriever->masked_token.normal_(0.0, 0.2);
}

NamedTensors SetBackboneTrainable(nn::Cut3rModel& model, bool freeze_encoder) {
  NamedTensors trainable;
  for (const auto& item : model->named_parameters(/*recurse=*/true)) {
    const std::string& name = item.key();
    const bool train = !IsRayMapBranch(name) && !IsRelativePose(name) && !(freeze_encoder && IsImageEncoder(name));
    item.value().set_requires_grad(train);
    if (train) trainable.emplace_back(name, item.value());
  }
  SCAL3R_THROW_CHECK(!trainable.empty()) << "no trainable backbone tensors in the model";
  return trainable;
}

std::vector<BackbonePrediction> BackboneTrainingForward(nn::Cut3rModel& model, const std::vector<torch::Tensor>& images) {
  SCAL3R_THROW_CHECK(!images.empty()) << "training forward without views";
  SCAL3R_THROW_CHECK(model->config.pose_head) << "training the backbone needs a pose head (pose_head=True)";
  const int64_t B = images[0].size(0);
  torch::Tensor state = model->InitialState();                              // [1, S, D]
  torch::Tensor mem = model->pose_retriever->mem.expand({B, -1, -1});       // [B, M, 2D]
  std::vector<BackbonePrediction> out;
  out.reserve(images.size());
  for (size_t i = 0; i < images.size(); ++i) {
    nn::Cut3rFrameOutput f = model->ForwardFrame(images[i], state, mem, i == 0, {});
    state = f.new_state;
    mem = f.new_mem;
    BackbonePrediction p;
    p.pts3d_self = f.head.pts3d_in_self_view;
    p.conf_self = f.head.conf_self;
    p.pts3d_other = f.head.pts3d_in_other_view;
    p.conf_other = f.head.conf;
    p.camera_pose = f.head.camera_pose;
    p.rgb = f.head.rgb;
    out.push_back(std::move(p));
  }
  return out;
}

std::vector<BackboneTarget> MakeBackboneTargets(const std::vector<torch::Tensor>& images,
                                                const std::vector<ViewTarget>& targets) {
  SCAL3R_THROW_CHECK(images.size() == targets.size()) << images.size() << " images for " << targets.size() << " targets";
  std::vector<BackboneTarget> out;
  for (size_t i = 0; i < targets.size(); ++i) {
    BackboneTarget t;
    t.pts3d = targets[i].pts3d;
    t.valid = targets[i].valid;
    t.sky = targets[i].sky;
    t.camera_pose = targets[i].camera_pose;
    t.img = images[i];
    out.push_back(std::move(t));
  }
  return out;
}

DepthMetrics EvaluateDepth(const std::vector<BackboneTarget>& targets, const std::vector<BackbonePrediction>& preds) {
  SCAL3R_THROW_CHECK(targets.size() == preds.size()) << targets.size() << " targets for " << preds.size() << " predictions";
  torch::NoGradGuard no_grad;
  double abs_rel = 0.0, delta1 = 0.0, flat_abs_rel = 0.0, flat_delta1 = 0.0;
  int64_t pixels = 0;
  DepthMetrics m;
  for (size_t i = 0; i < targets.size(); ++i) {
    const torch::Tensor cam_from_world = torch::inverse(targets[i].camera_pose.to(torch::kFloat64));  // [B, 4, 4]
    const torch::Tensor world = targets[i].pts3d.to(torch::kFloat64);                                // [B, H, W, 3]
    const torch::Tensor R = cam_from_world.slice(1, 2, 3).slice(2, 0, 3);                            // [B, 1, 3] z row
    const torch::Tensor t = cam_from_world.slice(1, 2, 3).select(2, 3);                              // [B, 1]
    const torch::Tensor gt = (world * R.view({-1, 1, 1, 3})).sum(-1) + t.view({-1, 1, 1});           // [B, H, W]
    const torch::Tensor pred = preds[i].pts3d_self.detach().select(-1, 2).to(torch::kFloat64).clamp_min(1e-6);
    const torch::Tensor valid = targets[i].valid.to(torch::kBool);
    for (int64_t b = 0; b < gt.size(0); ++b) {
      const torch::Tensor v = torch::logical_and(valid[b], gt[b] > 0);
      const torch::Tensor g = gt[b].index({v}), p = pred[b].index({v});
      if (g.numel() == 0) continue;
      const torch::Tensor g_median = Median(g);
      const torch::Tensor scaled = p * (g_median / Median(p));
      abs_rel += ((scaled - g).abs() / g).sum().item<double>();
      delta1 += (torch::maximum(scaled / g, g / scaled) < 1.25).sum().item<double>();
      flat_abs_rel += ((g_median - g).abs() / g).sum().item<double>();
      flat_delta1 += (torch::maximum(g_median / g, g / g_median) < 1.25).sum().item<double>();
      pixels += g.numel();
      ++m.frames;
    }
  }
  if (pixels > 0) {
    m.abs_rel = abs_rel / static_cast<double>(pixels);
    m.delta1 = delta1 / static_cast<double>(pixels);
    m.flat_abs_rel = flat_abs_rel / static_cast<double>(pixels);
    m.flat_delta1 = flat_delta1 / static_cast<double>(pixels);
  }
  return m;
}

std::string BackboneModelString(const std::string& s) {
  if (s.find('(') != std::string::npos) return s;
  const auto it = Presets().find(s);
  SCAL3R_THROW_CHECK(it != Presets().end()) << "unknown model preset '" << s << "' (known: "
                                            << JoinStrings(BackbonePresetNames(), ", ") << "; or a CUT3R model string)";
  return it->second;
}

std::vector<std::string> BackbonePresetNames() {
  std::vector<std::string> names;
  for (const auto& [name, s] : Presets()) names.push_back(name);
  return names;
}

}  // namespace train
}  // namespace scal3r
