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

}  // namespace
}  // namespace scal3r
