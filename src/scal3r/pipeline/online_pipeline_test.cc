#include "scal3r/pipeline/online_pipeline.h"

#include <limits>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace scal3r {
namespace {

nn::Cut3rModel TinyModel(const std::string& output_mode) {
  torch::manual_seed(4);
  nn::Cut3rConfig c = nn::Cut3rConfig::FromModelString(
      "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=16, pos_embed='RoPE100', rgb_head=True, "
      "pose_head=True, head_type='linear', output_mode='" + output_mode + "', enc_embed_dim=16, "
      "enc_depth=1, enc_num_heads=2, dec_embed_dim=16, dec_depth=4, dec_num_heads=2, "
      "state_dec_num_heads=2, local_mem_size=8, patch_size=8))");
  nn::Cut3rModel model(c);
  model->eval();
  return model;
}

TEST(OnlinePipeline, PlainCut3rRunsWithoutQueries) {
  OnlinePipelineOptions options;
  options.keyframes.num_init_frames = 1;
  OnlinePipeline pipeline(TinyModel("pts3d+pose"), options, 4);
  for (int i = 0; i < 4; ++i) {
    const ViewResult r = pipeline.ProcessView(torch::rand({1, 3, 16, 24}) * 2 - 1);
    EXPECT_TRUE(r.references.model_order.empty());
    EXPECT_EQ(r.frame.relative_poses.size(1), 0);
  }
  EXPECT_EQ(pipeline.Finalize().size(), 4u);
}

TEST(OnlinePipeline, Scal3rQueriesTheBufferAndGatesState) {
  OnlinePipelineOptions options;
  options.keyframes.num_init_frames = 1;
  // Nothing after the first frame is a keyframe: no score exceeds the largest double (an empty
  // bin's distance is replaced by it; only +inf, with no stored points at all, would).
  options.keyframes.overlap_threshold = std::numeric_limits<double>::max();
  options.keyframes.min_confidence = 1.0;     // (confidences are 1 + exp: every point is stored)
  options.gate = OnlinePipelineOptions::Gate::kOn;
  OnlinePipeline pipeline(TinyModel("pts3d+pose+relative_pose"), options, 4);
  const ViewResult first = pipeline.ProcessView(torch::rand({1, 3, 16, 24}) * 2 - 1);
  EXPECT_TRUE(first.state_committed);
  const ViewResult second = pipeline.ProcessView(torch::rand({1, 3, 16, 24}) * 2 - 1);
  EXPECT_EQ(second.references.model_order, (std::vector<frame_t>{0}));
  EXPECT_EQ(second.frame.relative_poses.size(1), 1);
  EXPECT_FALSE(second.keyframe.is_keyframe);
  EXPECT_FALSE(second.state_committed);  // gated: a non-keyframe runs read-only
}

// What no later view reads leaves memory (keep_all_state false): the held camera tokens stay
// within the buffer, the keyframes and the newest view, and every pose is the one of the pipeline
// that keeps everything, bit for bit (PGO with synchronous global solves, resets every 20 views).
TEST(OnlinePipeline, ForgetsWhatNoLaterViewReadsWithTheSameResult) {
  nn::Cut3rModel model = TinyModel("pts3d+pose+relative_pose");
  OnlinePipelineOptions options;
  options.keyframes.num_init_frames = 5;
  options.keyframes.overlap_threshold = std::numeric_limits<double>::max();  // keyframes: the first 5
  options.keyframes.min_confidence = 1.0;
  options.buffer.kf_window = 3;
  options.buffer.nkf_buffer_size = 2;
  options.pgo.background = false;
  options.pgo.global_every = 25;
  OnlinePipelineOptions keep_all = options;
  keep_all.keep_all_state = true;
  OnlinePipeline bounded(model, options, 80), full(model, keep_all, 80);
  torch::manual_seed(9);
  size_t most_held = 0;
  for (int i = 0; i < 80; ++i) {
    const torch::Tensor image = torch::rand({1, 3, 16, 24}) * 2 - 1;
    const bool reset = (i + 1) % 20 == 0;
    const ViewResult a = bounded.ProcessView(image, reset);
    const ViewResult b = full.ProcessView(image, reset);
    ASSERT_EQ(a.world_from_cam.ToMatrix(), b.world_from_cam.ToMatrix()) << "view " << i;
    ASSERT_EQ(a.chain_world_from_cam.ToMatrix(), b.chain_world_from_cam.ToMatrix()) << "view " << i;
    ASSERT_EQ(a.references.model_order, b.references.model_order) << "view " << i;
    most_held = std::max(most_held, bounded.held_tokens());
  }
  EXPECT_EQ(full.held_tokens(), 80u);
  EXPECT_EQ(bounded.keyframes().size(), 5u);
  // The buffer (3 keyframes + 2 non-keyframes + the newest), the 5 keyframes, the view itself.
  EXPECT_LE(most_held, 5u + 3u + 1u);
  EXPECT_LE(bounded.held_histories(), 2 * (5u + 3u + 1u));
  // Each held token holds its own 16 floats (dec_embed_dim), not the decoder output it was cut from.
  EXPECT_EQ(full.held_token_bytes(), 80u * 16u * sizeof(float));
  EXPECT_EQ(bounded.held_token_bytes(), bounded.held_tokens() * 16u * sizeof(float));
  const std::vector<Rigid3d> pa = bounded.Finalize(), pb = full.Finalize();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t v = 0; v < pa.size(); ++v) EXPECT_EQ(pa[v].ToMatrix(), pb[v].ToMatrix()) << v;
}

// With pgo_full_views, non-keyframes older than that leave the pose graph (fixed to their
// keyframe): the graph holds the keyframes and the recent views, and every view keeps a finite
// pose.
TEST(OnlinePipeline, OldNonKeyframesLeaveThePoseGraph) {
  nn::Cut3rModel model = TinyModel("pts3d+pose+relative_pose");
  OnlinePipelineOptions options;
  options.keyframes.num_init_frames = 5;
  options.keyframes.overlap_threshold = std::numeric_limits<double>::max();
  options.keyframes.min_confidence = 1.0;
  options.pgo.background = false;
  options.pgo_full_views = 15;
  OnlinePipelineOptions keep_all = options;
  keep_all.pgo_full_views = 0;
  OnlinePipeline bounded(model, options, 60), full(model, keep_all, 60);
  torch::manual_seed(10);
  size_t most = 0;
  for (int i = 0; i < 60; ++i) {
    const torch::Tensor image = torch::rand({1, 3, 16, 24}) * 2 - 1;
    bounded.ProcessView(image, (i + 1) % 25 == 0);
    full.ProcessView(image, (i + 1) % 25 == 0);
    if (i >= 30) most = std::max(most, bounded.graph_views());
  }
  EXPECT_EQ(full.graph_views(), 60u);
  // 5 keyframes + the last 15 views + the window's and the buffer's delay.
  EXPECT_LE(most, 5u + 15u + 12u);
  const std::vector<Rigid3d> a = bounded.Finalize(), b = full.Finalize();
  ASSERT_EQ(a.size(), 60u);
  ASSERT_EQ(b.size(), 60u);
  // (Random weights: the relative poses disagree with each other, so the two optima are not
  // compared here; backend/online_pose_graph_test measures the skeleton's accuracy.)
  for (size_t v = 0; v < a.size(); ++v) ASSERT_TRUE(a[v].ToMatrix().allFinite()) << v;
  EXPECT_EQ(a[0].ToMatrix(), b[0].ToMatrix());  // the anchored first view
}

// The STream3R backbone in the same loop, with the keyframe-only cache (the gate) and the global
// pose initialisation of its TUM setting: only committed views enter the KV cache.
TEST(OnlinePipeline, Stream3rKeyframeOnlyCache) {
  torch::manual_seed(5);
  nn::Stream3rConfig c;
  c.embed_dim = 16;
  c.dino_depth = 1;
  c.dino_heads = 2;
  c.dino_mlp_hidden = 32;
  c.depth = 2;
  c.num_heads = 2;
  c.mlp_hidden = 32;
  c.cam_trunk_depth = 1;
  c.cam_heads = 2;
  c.cam_mlp_hidden = 64;
  c.pose_branch_hidden = 16;
  c.dpt_layers = {0, 1, 1, 1};
  c.dpt_features = 8;
  c.dpt_out_channels = {8, 8, 8, 8};
  c.dpt_hidden = 8;
  c.rel_pose = true;
  c.prev_pose_proj_hidden = 32;
  c.rel_pose_decoder_hidden = 32;
  nn::Stream3rModel model(c);
  model->eval();
  auto backbone = std::make_shared<nn::Stream3rBackbone>(model);
  OnlinePipelineOptions options;
  options.keyframes.num_init_frames = 1;
  options.keyframes.overlap_threshold = std::numeric_limits<double>::max();
  options.keyframes.min_confidence = 1.0;
  options.gate = OnlinePipelineOptions::Gate::kOn;
  options.global_pose_init = true;
  options.global_prior_sigma = 0.01;
  options.loop_robust = false;
  OnlinePipeline pipeline(backbone, options, 4);
  const ViewResult first = pipeline.ProcessView(torch::rand({1, 3, 28, 42}) * 2 - 1);
  EXPECT_TRUE(first.state_committed);
  EXPECT_EQ(backbone->stream().cache().num_frames, 1);
  for (int i = 0; i < 3; ++i) {
    const ViewResult r = pipeline.ProcessView(torch::rand({1, 3, 28, 42}) * 2 - 1);
    EXPECT_EQ(r.frame.relative_poses.size(1), 1);  // the keyframe 0 (nkf 0 drops the others)
    EXPECT_FALSE(r.state_committed);
    EXPECT_EQ(backbone->stream().cache().num_frames, 1);
  }
  const std::vector<Rigid3d> poses = pipeline.Finalize();
  ASSERT_EQ(poses.size(), 4u);
  for (const Rigid3d& p : poses) EXPECT_TRUE(p.translation().allFinite());
}

}  // namespace
}  // namespace scal3r
