// The loop-closure path of the pipeline end to end on the tiny fixture models: a revisited frame
// is found by the DINOv2+SALAD detector and its keyframe is re-injected as the first reference of
// the next view, whose relative pose then enters the pose graph as a loop edge.
#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/pipeline/online_pipeline.h"
#include "scal3r/pipeline/salad_fixture_testing.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

TEST(LoopInjection, RevisitBecomesAReference) {
  const auto cut3r = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
  const auto salad = testing::DataDir("SCAL3R_SALAD_FIXTURE", "fixtures/salad_tiny");
  SCAL3R_SKIP_IF_MISSING(cut3r);
  SCAL3R_SKIP_IF_MISSING(salad / "dino_salad.ckpt");
  torch::set_num_threads(2);
  torch::manual_seed(9);
  nn::LoadedCut3r model = nn::LoadCut3r(cut3r);
  OnlinePipelineOptions options;
  nn::LoopDescriptorModel loop_model = testing::LoadSaladFixture(salad, &options);
  options.keyframes.num_init_frames = 2;
  options.keyframes.overlap_threshold = 1e-12;  // every confident view is a keyframe
  options.keyframes.min_confidence = 1.0;
  options.loop.temporal_gap = 4;
  options.loop.similarity_threshold = 0.99;
  options.loop.nms_window = 1;
  OnlinePipeline pipeline(model.model, options, 12, loop_model);
  std::vector<torch::Tensor> frames;
  for (int i = 0; i < 8; ++i) frames.push_back(torch::rand({1, 3, 64, 96}) * 2 - 1);
  frames.push_back(frames[3].clone());  // view 8 revisits view 3
  frames.push_back(torch::rand({1, 3, 64, 96}) * 2 - 1);
  std::vector<ViewResult> results;
  for (const auto& f : frames) results.push_back(pipeline.ProcessView(f));
  ASSERT_TRUE(results[8].keyframe.is_keyframe);
  ASSERT_EQ(results[8].loops.size(), 1u);
  EXPECT_EQ(results[8].loops[0].past_frame, 3);
  EXPECT_GT(results[8].loops[0].similarity, 0.99f);
  // View 9 queries the loop keyframe first.
  ASSERT_FALSE(results[9].references.model_order.empty());
  EXPECT_EQ(results[9].references.model_order.front(), 3);
  EXPECT_EQ(results[9].references.loop_references, (std::vector<frame_t>{3}));
  const std::vector<Rigid3d> poses = pipeline.Finalize();
  EXPECT_EQ(poses.size(), frames.size());
}

}  // namespace
}  // namespace scal3r
