// The backbone stage (train/backbone_training.h, Trainer::StepBackbone): the reference's
// from-scratch initialisation, the trainable set with and without the encoder, a tiny model
// overfitting one batch of a known scene, deterministic resume from a checkpoint, the depth
// metrics on hand-computed cases, and the presets.
#include <cmath>

#include <gtest/gtest.h>

#include "scal3r/train/backbone_training.h"
#include "scal3r/train/trainer.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace train {
namespace {

std::string TinyModelString(bool rgb) {
  return std::string("ARCroco3DStereo(ARCroco3DStereoConfig(state_size=16, state_pe='2d', pos_embed='RoPE100', "
                     "rgb_head=") + (rgb ? "True" : "False") +
         ", pose_head=True, head_type='linear', output_mode='pts3d+pose', enc_embed_dim=32, enc_depth=2, "
         "enc_num_heads=2, dec_embed_dim=32, dec_depth=2, dec_num_heads=2, state_dec_num_heads=2, "
         "local_mem_size=8, ray_enc_depth=1, patch_size=8))";
}

nn::Cut3rModel TinyModel(bool rgb = false, uint64_t seed = 0) {
  torch::manual_seed(seed);
  nn::Cut3rModel model(nn::Cut3rConfig::FromModelString(TinyModelString(rgb)));
  InitializeFromScratch(model);
  return model;
}

double Std(const torch::Tensor& t) { return t.std().item<double>(); }
double MaxAbs(const torch::Tensor& t) { return t.abs().max().item<double>(); }

TEST(BackboneTrainingTest, FromScratchInitialisationIsTheReferences) {
  nn::Cut3rModel model = TinyModel();
  // CroCo parts: xavier-uniform, zero bias. qkv of an encoder block is [3E, E].
  const auto check_xavier = [](const torch::Tensor& w, const torch::Tensor& b) {
    const double bound = std::sqrt(6.0 / static_cast<double>(w.size(0) + w.size(1)));
    EXPECT_LE(MaxAbs(w), bound);
    EXPECT_NEAR(Std(w), bound / std::sqrt(3.0), 0.15 * bound / std::sqrt(3.0));
    if (b.defined()) EXPECT_EQ(MaxAbs(b), 0.0);
  };
  const auto params = model->named_parameters();
  for (const auto& item : params) {
    const std::string& name = item.key();
    const torch::Tensor& w = item.value();
    if (w.dim() != 2 || !EndsWith(name, ".weight")) continue;
    const std::string bias = name.substr(0, name.size() - 6) + "bias";
    const torch::Tensor* b = params.find(bias);
    if (StartsWith(name, "enc_blocks.") || StartsWith(name, "dec_blocks.") || StartsWith(name, "decoder_embed.")) {
      SCOPED_TRACE(name);
      check_xavier(w, b != nullptr ? *b : torch::Tensor());
    }
  }
  // Everything created after CroCoNet.__init__ keeps PyTorch's default: kaiming-uniform(a = sqrt 5),
  // bound 1 / sqrt(fan_in), so a square [32, 32] weight stays below 0.177 while xavier would reach 0.306.
  const torch::Tensor state_w = params["dec_blocks_state.0.attn.proj.weight"];
  EXPECT_LE(MaxAbs(state_w), 1.0 / std::sqrt(32.0));
  EXPECT_GT(MaxAbs(state_w), 0.8 / std::sqrt(32.0));
  // The image patch embed: xavier on the flattened [E, 3 p^2] weight; bias 0.
  const torch::Tensor& pe = model->patch_embed->proj->weight;
  const double pe_bound = std::sqrt(6.0 / (3.0 * 64.0 + 32.0));
  EXPECT_LE(MaxAbs(pe), pe_bound);
  EXPECT_GT(MaxAbs(pe), 0.95 * pe_bound);
  EXPECT_EQ(MaxAbs(model->patch_embed->proj->bias), 0.0);
  // Tokens: register N(0, 1); pose and masked tokens N(0, 0.02^2); memory slots N(0, 0.2^2).
  EXPECT_NEAR(Std(model->register_tokens->weight), 1.0, 0.12);
  EXPECT_NEAR(Std(model->pose_retriever->mem), 0.2, 0.02);
  EXPECT_LT(MaxAbs(model->pose_token), 0.02 * 5);
  EXPECT_GT(MaxAbs(model->pose_token), 0.02 * 0.5);
  // LayerNorms 1 / 0.
  EXPECT_EQ(MaxAbs(model->enc_norm->weight - 1.0), 0.0);
  // Seeded: the same seed, the same model.
  nn::Cut3rModel again = TinyModel();
  EXPECT_TRUE(torch::equal(again->named_parameters()["enc_blocks.0.attn.qkv.weight"],
                           params["enc_blocks.0.attn.qkv.weight"]));
}

// A known scene: a textured plane z = 2 + 0.3 x seen by cameras sliding along x; the images are
// the plane's texture, so the geometry is learnable from them.
struct Scene {
  std::vector<torch::Tensor> images;
  std::vector<ViewTarget> targets;
};

Scene PlaneScene(int64_t B, int64_t views, int64_t H, int64_t W) {
  Scene s;
  torch::manual_seed(7);
  const float fx = 40.f, cx = (W - 1) / 2.f, cy = (H - 1) / 2.f;
  const torch::Tensor v = torch::arange(H).to(torch::kFloat32).view({H, 1}).expand({H, W});
  const torch::Tensor u = torch::arange(W).to(torch::kFloat32).view({1, W}).expand({H, W});
  for (int64_t i = 0; i < views; ++i) {
    std::vector<torch::Tensor> img, pts, pose;
    for (int64_t b = 0; b < B; ++b) {
      const float tx = 0.1f * static_cast<float>(i) + 0.05f * static_cast<float>(b);
      // Ray (x, y, 1) * z with z = (2 + 0.3 tx) / (1 - 0.3 x): the plane z_w = 2 + 0.3 x_w.
      const torch::Tensor x = (u - cx) / fx, y = (v - cy) / fx;
      const torch::Tensor z = (2.0f + 0.3f * tx) / (1.0f - 0.3f * x);
      const torch::Tensor world = torch::stack({x * z + tx, y * z, z}, -1);  // [H, W, 3]
      pts.push_back(world);
      const torch::Tensor xw = world.select(-1, 0), yw = world.select(-1, 1);
      img.push_back(torch::stack({torch::sin(6.f * xw), torch::cos(5.f * yw), torch::sin(3.f * (xw + yw))}, 0));
      torch::Tensor T = torch::eye(4);
      T[0][3] = tx;
      pose.push_back(T);
    }
    s.images.push_back(torch::stack(img));
    ViewTarget t;
    t.pts3d = torch::stack(pts);
    t.valid = torch::ones({B, H, W}, torch::kBool);
    t.sky = torch::zeros({B, H, W}, torch::kBool);
    t.camera_pose = torch::stack(pose);
    s.targets.push_back(t);
  }
  return s;
}

TEST(BackboneTrainingTest, TrainableSetAndFrozenEncoder) {
  nn::Cut3rModel model = TinyModel();
  const NamedTensors all = SetBackboneTrainable(model, false);
  for (const auto& [name, p] : all) {
    EXPECT_FALSE(StartsWith(name, "enc_blocks_ray_map.") || StartsWith(name, "patch_embed_ray_map.") ||
                 name == "masked_ray_map_token") << name;
  }
  EXPECT_FALSE(model->named_parameters()["enc_blocks_ray_map.0.mlp.fc1.weight"].requires_grad());
  OptimizerOptions opt;
  opt.lr = 1e-3;
  opt.warmup_epochs = 0.0;
  opt.epochs = 1.0;
  BackboneStageOptions frozen;
  frozen.freeze_encoder = true;
  Trainer trainer(model, opt, frozen);
  for (const auto& [name, p] : trainer.trainable()) {
    EXPECT_FALSE(StartsWith(name, "enc_blocks.") || StartsWith(name, "patch_embed.")) << name;
  }
  const torch::Tensor enc_before = model->named_parameters()["enc_blocks.0.mlp.fc1.weight"].detach().clone();
  std::map<std::string, torch::Tensor> before;
  for (const auto& [name, p] : trainer.trainable()) before[name] = p.detach().clone();
  const Scene scene = PlaneScene(2, 3, 16, 24);
  const torch::Tensor metric = torch::zeros({2}, torch::kBool);
  trainer.StepBackbone(scene.images, MakeBackboneTargets(scene.images, scene.targets), metric, 0.5);
  EXPECT_TRUE(torch::equal(enc_before, model->named_parameters()["enc_blocks.0.mlp.fc1.weight"].detach()));
  // The gradient reached every trainable tensor except those the loss cannot depend on: the
  // masked tokens (image-only inputs never use them; the reference's optimiser holds them too), and
  // in the memory's write blocks the cross-attention's query/key biases and the norm before it,
  // because that attention reads a single token (softmax over one key is 1).
  const auto structurally_constant = [](const std::string& name) {
    if (name == "masked_img_token" || name == "pose_retriever.masked_token") return true;
    if (!StartsWith(name, "pose_retriever.write_blocks.")) return false;
    return EndsWith(name, "cross_attn.projq.bias") || EndsWith(name, "cross_attn.projk.bias") ||
           EndsWith(name, "norm2.weight") || EndsWith(name, "norm2.bias");
  };
  int changed = 0;
  for (const auto& [name, p] : trainer.trainable()) {
    const bool moved = !torch::equal(before[name], p.detach());
    if (structurally_constant(name)) {
      if (p.dim() == 1) EXPECT_FALSE(moved) << name << " moved (no decay on 1-D tensors, so a gradient reached it)";
      continue;
    }
    EXPECT_TRUE(moved) << name << " got no update";
    changed += moved;
  }
  EXPECT_GT(changed, 40);
}

TEST(BackboneTrainingTest, OverfitsAKnownSceneWithEveryLossTerm) {
  nn::Cut3rModel model = TinyModel(/*rgb=*/true);
  OptimizerOptions opt;
  opt.lr = 2e-3;
  opt.min_lr = 2e-3;
  opt.warmup_epochs = 0.0;
  opt.epochs = 1.0;
  Trainer trainer(model, opt, BackboneStageOptions{});
  const Scene scene = PlaneScene(2, 3, 16, 24);
  const auto targets = MakeBackboneTargets(scene.images, scene.targets);
  const torch::Tensor metric = torch::zeros({2}, torch::kBool);
  torch::set_num_threads(1);
  Cut3rLoss first, last;
  StepStats s0 = trainer.StepBackbone(scene.images, targets, metric, 0.0, &first);
  EXPECT_GT(s0.rgb, 0.0);   // the RGB head is trained
  EXPECT_GT(s0.pose, 0.0);
  DepthMetrics d0, d1;
  {
    torch::NoGradGuard ng;
    d0 = EvaluateDepth(targets, BackboneTrainingForward(model, scene.images));
  }
  StepStats s;
  for (int k = 0; k < 60; ++k) s = trainer.StepBackbone(scene.images, targets, metric, 0.0, &last);
  {
    torch::NoGradGuard ng;
    d1 = EvaluateDepth(targets, BackboneTrainingForward(model, scene.images));
  }
  EXPECT_LT(s.points, 0.6 * s0.points) << s0.points << " -> " << s.points;
  EXPECT_LT(s.pose, 0.5 * s0.pose) << s0.pose << " -> " << s.pose;
  EXPECT_LT(s.rgb, 0.5 * s0.rgb) << s0.rgb << " -> " << s.rgb;
  EXPECT_LT(d1.abs_rel, 0.5 * d0.abs_rel) << d0.abs_rel << " -> " << d1.abs_rel;
  EXPECT_EQ(trainer.step(), 61);
}

TEST(BackboneTrainingTest, ResumeIsDeterministic) {
  const auto dir = testing::MakeTempDir("backbone_resume");
  const Scene scene = PlaneScene(2, 2, 16, 24);
  const auto targets = MakeBackboneTargets(scene.images, scene.targets);
  const torch::Tensor metric = torch::ones({2}, torch::kBool);
  OptimizerOptions opt;
  opt.lr = 1e-3;
  opt.warmup_epochs = 0.5;
  opt.epochs = 2.0;
  torch::set_num_threads(1);
  Trainer straight(TinyModel(), opt, BackboneStageOptions{});
  for (int k = 0; k < 3; ++k) straight.StepBackbone(scene.images, targets, metric, 0.3 * k);
  Trainer first(TinyModel(), opt, BackboneStageOptions{});
  for (int k = 0; k < 2; ++k) first.StepBackbone(scene.images, targets, metric, 0.3 * k);
  first.SaveCheckpoint(dir / "ckpt.safetensors", TinyModelString(false), {{"next_epoch", 0}});
  Trainer resumed(TinyModel(/*rgb=*/false, /*seed=*/99), opt, BackboneStageOptions{});  // other weights: all restored
  const auto meta = resumed.LoadCheckpoint(dir / "ckpt.safetensors");
  EXPECT_EQ(resumed.step(), 2);
  EXPECT_EQ(meta.value("next_epoch", -1), 0);
  resumed.StepBackbone(scene.images, targets, metric, 0.6);
  ASSERT_EQ(straight.trainable().size(), resumed.trainable().size());
  for (size_t i = 0; i < straight.trainable().size(); ++i) {
    const auto& [name, a] = straight.trainable()[i];
    const auto& b = resumed.trainable()[i].second;
    EXPECT_TRUE(torch::allclose(a, b, 1e-5, 1e-6)) << name << " differs after resuming";
  }
  std::filesystem::remove_all(dir);
}

TEST(BackboneTrainingTest, DepthMetricsOnKnownCases) {
  const int64_t H = 4, W = 4;
  BackboneTarget t;
  // Camera at x = 1 looking down +z; the world points at depth 2.
  t.camera_pose = torch::eye(4).unsqueeze(0);
  t.camera_pose[0][0][3] = 1.0;
  t.pts3d = torch::zeros({1, H, W, 3});
  t.pts3d.select(-1, 0).fill_(1.0);
  t.pts3d.select(-1, 2).fill_(2.0);
  t.valid = torch::ones({1, H, W}, torch::kBool);
  t.valid[0][0][0] = false;  // ignored whatever is predicted there
  BackbonePrediction p;
  p.pts3d_self = torch::zeros({1, H, W, 3});
  p.pts3d_self.select(-1, 2).fill_(7.0);  // any scale: the median scale removes it
  p.pts3d_self[0][0][0][2] = 1000.0;
  DepthMetrics m = EvaluateDepth({t}, {p});
  EXPECT_EQ(m.frames, 1);
  EXPECT_NEAR(m.abs_rel, 0.0, 1e-12);
  EXPECT_NEAR(m.delta1, 1.0, 1e-12);
  // Alternate rows twice as deep (8 of 15 valid pixels): the median prediction is the shallow
  // value, scale 2/7, so the deep ones are off by 100 % and fail delta1.
  for (int64_t y = 0; y < H; y += 2) p.pts3d_self[0][y].select(-1, 2).fill_(14.0);
  m = EvaluateDepth({t}, {p});
  const double deep = 7.0;  // rows 0 and 2 without pixel (0, 0)
  EXPECT_NEAR(m.abs_rel, deep / 15.0, 1e-9);
  EXPECT_NEAR(m.delta1, 1.0 - deep / 15.0, 1e-9);
  // The GT is flat here, so the flat baseline is perfect.
  EXPECT_NEAR(m.flat_abs_rel, 0.0, 1e-12);
  EXPECT_NEAR(m.flat_delta1, 1.0, 1e-12);
  // A slanted GT: columns 0..3 at depths 2, 3, 4, 5. Valid pixels: 3 in column 0 (pixel (0, 0) is
  // invalid), 4 in the others; the lower median of the 15 is 4, the flat prediction.
  for (int64_t x = 0; x < W; ++x) t.pts3d.select(2, x).select(-1, 2).fill_(2.0 + static_cast<double>(x));
  m = EvaluateDepth({t}, {p});
  const double expected = (3 * (2.0 / 2.0) + 4 * (1.0 / 3.0) + 4 * 0.0 + 4 * (1.0 / 5.0)) / 15.0;
  EXPECT_NEAR(m.flat_abs_rel, expected, 1e-9);
  EXPECT_NEAR(m.flat_delta1, 4.0 / 15.0, 1e-9);  // only depth 4 passes (5 / 4 = 1.25 is not < 1.25)
}

TEST(BackboneTrainingTest, PresetsParseAndUnknownOnesAreNamed) {
  for (const std::string& name : BackbonePresetNames()) {
    const nn::Cut3rConfig c = nn::Cut3rConfig::FromModelString(BackboneModelString(name));
    EXPECT_TRUE(c.pose_head) << name;
    EXPECT_FALSE(c.relative_pose) << name;
    EXPECT_EQ(c.head_type, "linear") << name;
  }
  EXPECT_EQ(BackboneModelString(TinyModelString(false)), TinyModelString(false));
  try {
    BackboneModelString("w1024-huge");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("w1024-huge"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("w128-d4-p8"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace train
}  // namespace scal3r
