// OnlinePipeline::SaveState / LoadState: a pipeline saved between views and loaded into a fresh
// one (a fresh backbone of the same model, as a resumed process builds it) goes on exactly as the
// uninterrupted pipeline: every later pose, reference, keyframe and loop, and the final poses, bit
// for bit. On the tiny fixture models: CUT3R with loop closure (revisited frames), STream3R with
// its KV cache; resets, keyframe-gated state, synchronous global solves and pose-graph retirements
// on.
#include <limits>
#include <sstream>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/nn/stream3r_loader.h"
#include "scal3r/pipeline/online_pipeline.h"
#include "scal3r/pipeline/salad_fixture_testing.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

constexpr int kViews = 48;

OnlinePipelineOptions Options() {
  OnlinePipelineOptions options;
  options.keyframes.num_init_frames = 2;
  options.keyframes.overlap_threshold = 3.0;  // (tiny random models: about half the views are keyframes)
  options.keyframes.min_confidence = 1.0;
  options.buffer.kf_window = 3;
  options.buffer.nkf_buffer_size = 2;
  options.gate = OnlinePipelineOptions::Gate::kOn;
  options.pgo.background = false;
  options.pgo.global_every = 10;
  options.pgo.loop_gap = 5;
  options.pgo_full_views = 6;  // retirements well within the sequence
  return options;
}

// Frames with revisits: every 7th repeats a frame 5 views back.
std::vector<torch::Tensor> Frames(int64_t height, int64_t width) {
  torch::manual_seed(21);
  std::vector<torch::Tensor> frames;
  for (int i = 0; i < kViews; ++i) {
    frames.push_back(i % 7 == 6 ? frames[static_cast<size_t>(i - 5)].clone()
                                : torch::rand({1, 3, height, width}) * 2 - 1);
  }
  return frames;
}

std::string Save(const OnlinePipeline& pipeline) {
  std::ostringstream os;
  BinaryWriter w(&os);
  pipeline.SaveState(w);
  EXPECT_TRUE(w.good());
  return os.str();
}

// Runs `make()`'s pipeline over the frames uninterrupted, and again saved after `save_at` views
// (a second save from the loaded one after `save_again_at`), each time loaded into a fresh one.
void ExpectResumedRunIsIdentical(const std::function<std::unique_ptr<OnlinePipeline>()>& make,
                                 const std::vector<torch::Tensor>& frames, int save_at, int save_again_at,
                                 int* loops_seen) {
  const auto reset = [](int i) { return (i + 1) % 16 == 0; };
  std::unique_ptr<OnlinePipeline> full = make();
  std::vector<ViewResult> expected;
  for (int i = 0; i < kViews; ++i) expected.push_back(full->ProcessView(frames[static_cast<size_t>(i)], reset(i)));
  const std::vector<Rigid3d> expected_final = full->Finalize();

  std::unique_ptr<OnlinePipeline> run = make();
  for (int i = 0; i < kViews; ++i) {
    if (i == save_at || i == save_again_at) {
      const std::string bytes = Save(*run);
      run = make();
      BinaryReader r(bytes, "checkpoint at view " + std::to_string(i));
      run->LoadState(r, torch::kCPU);
      EXPECT_TRUE(r.at_end());
      ASSERT_EQ(run->num_views(), i);
    }
    const ViewResult got = run->ProcessView(frames[static_cast<size_t>(i)], reset(i));
    const ViewResult& want = expected[static_cast<size_t>(i)];
    ASSERT_EQ(got.world_from_cam.ToMatrix(), want.world_from_cam.ToMatrix()) << "view " << i;
    ASSERT_EQ(got.chain_world_from_cam.ToMatrix(), want.chain_world_from_cam.ToMatrix()) << "view " << i;
    ASSERT_EQ(got.references.model_order, want.references.model_order) << "view " << i;
    ASSERT_EQ(got.keyframe.is_keyframe, want.keyframe.is_keyframe) << "view " << i;
    ASSERT_EQ(got.state_committed, want.state_committed) << "view " << i;
    ASSERT_EQ(got.loops.size(), want.loops.size()) << "view " << i;
    ASSERT_TRUE(torch::equal(got.frame.points_cam, want.frame.points_cam)) << "view " << i;
    *loops_seen += static_cast<int>(got.loops.size());
  }
  EXPECT_EQ(run->keyframes(), full->keyframes());
  EXPECT_LT(run->keyframes().size(), static_cast<size_t>(kViews));
  const std::vector<Rigid3d> final_poses = run->Finalize();
  EXPECT_EQ(run->graph_views(), full->graph_views());
  EXPECT_EQ(run->graph_factors(), full->graph_factors());
  EXPECT_LT(run->graph_views(), static_cast<size_t>(kViews));  // views retired, across the saves
  ASSERT_EQ(final_poses.size(), expected_final.size());
  for (size_t v = 0; v < final_poses.size(); ++v) {
    ASSERT_EQ(final_poses[v].ToMatrix(), expected_final[v].ToMatrix()) << "final pose " << v;
  }
}

TEST(PipelineCheckpoint, Cut3rWithLoopClosureGoesOnBitForBit) {
  const auto cut3r = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
  const auto salad = testing::DataDir("SCAL3R_SALAD_FIXTURE", "fixtures/salad_tiny");
  SCAL3R_SKIP_IF_MISSING(cut3r);
  SCAL3R_SKIP_IF_MISSING(salad / "dino_salad.ckpt");
  torch::set_num_threads(2);
  nn::LoadedCut3r model = nn::LoadCut3r(cut3r);
  OnlinePipelineOptions options = Options();
  nn::LoopDescriptorModel loop_model = testing::LoadSaladFixture(salad, &options);
  options.loop.temporal_gap = 3;
  options.loop.similarity_threshold = 0.99;
  options.loop.nms_window = 1;
  const auto make = [&] { return std::make_unique<OnlinePipeline>(model.model, options, kViews, loop_model); };
  int loops = 0;
  ExpectResumedRunIsIdentical(make, Frames(64, 96), 19, 33, &loops);
  EXPECT_GT(loops, 0) << "the revisits close no loop: the test would not see the loop index";
}

TEST(PipelineCheckpoint, Stream3rGoesOnBitForBit) {
  const auto dir = testing::DataDir("SCAL3R_STREAM3R_FIXTURE", "fixtures/stream3r_tiny");
  SCAL3R_SKIP_IF_MISSING(dir / "model.pth");
  torch::set_num_threads(2);
  nn::LoadedStream3r model = nn::LoadStream3r(dir / "model.pth");  // config.json next to it
  OnlinePipelineOptions options = Options();
  options.buffer.max_ref_frames = 2;
  // Keyframes: the first two (the tiny model's world points overlap nothing); every view writes the
  // cache, which then holds many frames (causal) or is trimmed (window).
  options.keyframes.overlap_threshold = std::numeric_limits<double>::max();
  options.gate = OnlinePipelineOptions::Gate::kOff;
  for (const int64_t window : {int64_t{0}, int64_t{3}}) {  // causal cache, and anchor + last 3
    SCOPED_TRACE("cache window " + std::to_string(window));
    nn::Stream3rStreamOptions stream;
    stream.window = window;
    const auto make = [&] {
      return std::make_unique<OnlinePipeline>(std::make_shared<nn::Stream3rBackbone>(model.model, stream), options,
                                              kViews);
    };
    int loops = 0;
    ExpectResumedRunIsIdentical(make, Frames(28, 42), 13, 29, &loops);
  }
}

TEST(PipelineCheckpoint, ForeignOrShortStateIsNamed) {
  const auto cut3r = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
  SCAL3R_SKIP_IF_MISSING(cut3r);
  nn::LoadedCut3r model = nn::LoadCut3r(cut3r);
  OnlinePipeline pipeline(model.model, Options(), 8);
  for (int i = 0; i < 3; ++i) pipeline.ProcessView(torch::rand({1, 3, 64, 96}) * 2 - 1);
  const std::string bytes = Save(pipeline);
  {
    OnlinePipeline fresh(model.model, Options(), 8);
    BinaryReader r(bytes.substr(0, bytes.size() / 2), "half.bin");
    EXPECT_THROW(
        {
          try {
            fresh.LoadState(r, torch::kCPU);
          } catch (const Error& e) {
            EXPECT_NE(std::string(e.what()).find("half.bin: "), std::string::npos) << e.what();
            throw;
          }
        },
        Error);
  }
  {
    OnlinePipelineOptions no_pgo = Options();
    no_pgo.enable_pgo = false;
    OnlinePipeline other(model.model, no_pgo, 8);
    BinaryReader r(bytes, "other.bin");
    EXPECT_THROW(other.LoadState(r, torch::kCPU), Error);
  }
  {
    OnlinePipeline fresh(model.model, Options(), 8);
    BinaryReader r("not a checkpoint at all", "text.bin");
    EXPECT_THROW(fresh.LoadState(r, torch::kCPU), Error);
  }
}

}  // namespace
}  // namespace scal3r
