// A NaN or Inf in a backbone output drops that view and the run goes on: a real backbone wrapped
// to poison one output of chosen views (the only way to make a trained model emit NaN on demand),
// through OnlinePipeline (a tiny random model) and through RunReconstruction (the committed
// demonstration model on a rendered sequence): run.json lists the view, every output stays finite.
#include <cmath>
#include <limits>
#include <map>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/io/ply_writer.h"
#include "scal3r/io/run_cameras.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/pipeline/online_pipeline.h"
#include "scal3r/pipeline/reconstruction.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

// Forwards to a real backbone; on the views of `poison` (counted over Step calls) it writes NaN
// (or +Inf) into the named output.
class PoisonedBackbone : public nn::Backbone {
 public:
  PoisonedBackbone(std::shared_ptr<nn::Backbone> inner, std::map<int, std::string> poison, bool inf = false)
      : inner_(std::move(inner)), poison_(std::move(poison)), inf_(inf) {}
  std::string name() const override { return inner_->name(); }
  bool has_relative_pose() const override { return inner_->has_relative_pose(); }
  bool has_absolute_pose() const override { return inner_->has_absolute_pose(); }
  nn::BackboneFrame Step(const torch::Tensor& image, const std::vector<torch::Tensor>& refs, bool reset) override {
    nn::BackboneFrame f = inner_->Step(image, refs, reset);
    const auto it = poison_.find(step_++);
    if (it != poison_.end()) {
      torch::Tensor* t = it->second == "relative_poses" ? &f.relative_poses
                         : it->second == "camera_token" ? &f.camera_token
                                                        : &f.points_cam;
      *t = t->contiguous().clone();
      t->view({-1})[t->numel() / 2] = inf_ ? std::numeric_limits<float>::infinity() : std::nanf("");
    }
    return f;
  }
  void Commit() override {
    ++commits_;
    inner_->Commit();
  }
  void Discard() override { inner_->Discard(); }
  void Reset() override { inner_->Reset(); }
  void set_precision(nn::Precision p) override { inner_->set_precision(p); }
  int commits() const { return commits_; }

 private:
  std::shared_ptr<nn::Backbone> inner_;
  std::map<int, std::string> poison_;
  bool inf_;
  int step_ = 0, commits_ = 0;
};

bool Finite(const Rigid3d& p) { return p.ToMatrix().allFinite(); }

TEST(NonFinite, APoisonedViewIsDroppedAndTheStreamGoesOn) {
  torch::manual_seed(4);
  nn::Cut3rModel model(nn::Cut3rConfig::FromModelString(
      "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=16, pos_embed='RoPE100', rgb_head=True, pose_head=True, "
      "head_type='linear', output_mode='pts3d+pose+relative_pose', enc_embed_dim=16, enc_depth=1, enc_num_heads=2, "
      "dec_embed_dim=16, dec_depth=4, dec_num_heads=2, state_dec_num_heads=2, local_mem_size=8, patch_size=8))"));
  model->eval();
  auto backbone = std::make_shared<PoisonedBackbone>(std::make_shared<nn::Cut3rBackbone>(model),
                                                     std::map<int, std::string>{{3, "relative_poses"}, {6, "camera_token"}});
  OnlinePipelineOptions options;
  options.keyframes.num_init_frames = 1;
  options.keyframes.min_confidence = 1.0;
  OnlinePipeline pipeline(backbone, options, 10);
  std::vector<ViewResult> views;
  for (int i = 0; i < 10; ++i) views.push_back(pipeline.ProcessView(torch::rand({1, 3, 16, 24}) * 2 - 1));
  for (int i = 0; i < 10; ++i) {
    const std::string expected = i == 3 ? "relative_poses" : i == 6 ? "camera_token" : "";
    EXPECT_EQ(views[static_cast<size_t>(i)].non_finite, expected) << i;
    EXPECT_TRUE(Finite(views[static_cast<size_t>(i)].world_from_cam)) << i;
  }
  for (const int d : {3, 6}) {
    const ViewResult& v = views[static_cast<size_t>(d)];
    EXPECT_FALSE(v.keyframe.is_keyframe);
    EXPECT_FALSE(v.state_committed);
    EXPECT_TRUE(v.loops.empty());
    // No later view takes it as a reference.
    for (int later = d + 1; later < 10; ++later) {
      const auto& refs = views[static_cast<size_t>(later)].references.model_order;
      EXPECT_EQ(std::count(refs.begin(), refs.end(), static_cast<frame_t>(d)), 0) << d << " in " << later;
    }
  }
  // The views after the dropped ones have references again and finite relative poses.
  EXPECT_FALSE(views[4].references.model_order.empty());
  EXPECT_TRUE(torch::isfinite(views[4].frame.relative_poses).all().item<bool>());
  const std::vector<Rigid3d> final_poses = pipeline.Finalize();
  ASSERT_EQ(final_poses.size(), 10u);
  for (const Rigid3d& p : final_poses) EXPECT_TRUE(Finite(p));
  // The identity link is a dropped view's only factor: at the optimum it has the previous pose.
  for (const int d : {3, 6}) {
    EXPECT_LT((final_poses[static_cast<size_t>(d)].translation() - final_poses[static_cast<size_t>(d - 1)].translation()).norm(),
              1e-6);
  }
  EXPECT_EQ(FirstNonFiniteOutput(views[5].frame), "");
}

TEST(NonFinite, ARunListsTheDroppedViewAndWritesFiniteOutputs) {
  const std::filesystem::path model = std::filesystem::path(SCAL3R_SOURCE_DIR) / "models" / "scal3r-synth.safetensors";
  if (!std::filesystem::exists(model)) GTEST_SKIP() << model << " is not committed (models/README.md)";
  const auto dir = testing::MakeTempDir("non_finite_run");
  ReconstructionOptions o;
  o.input = "synth:indoor?seed=1001&frames=12&fps=10";
  o.weights = model;
  o.out = dir / "run";
  o.wrap_backbone = [](std::shared_ptr<nn::Backbone> b) -> std::shared_ptr<nn::Backbone> {
    return std::make_shared<PoisonedBackbone>(b, std::map<int, std::string>{{0, "points_cam"}, {5, "points_cam"}},
                                              /*inf=*/true);
  };
  const ReconstructionSummary s = RunReconstruction(o);
  EXPECT_EQ(s.frames, 12);
  EXPECT_EQ(s.dropped_views, 2);
  const auto run = nlohmann::json::parse(ReadFileToString(o.out / "run.json"));
  ASSERT_EQ(run["dropped_views"].size(), 2u) << run["dropped_views"].dump();
  EXPECT_EQ(run["dropped_views"][1]["view"].get<int>(), 5);
  EXPECT_EQ(run["dropped_views"][1]["frame"].get<int>(), 5);
  EXPECT_EQ(run["dropped_views"][1]["output"].get<std::string>(), "points_cam");
  EXPECT_EQ(run["summary"]["dropped_views"].get<int>(), 2);
  // One finite pose per frame; finite intrinsics (the first frame's are the default, the sixth
  // repeats the fifth's); a readable cloud.
  const Trajectory t = ReadTumTrajectory(o.out / "trajectory.tum");
  ASSERT_EQ(t.size(), 12u);
  for (const auto& m : t.world_from_cam) EXPECT_TRUE(m.allFinite());
  const RunCameras cameras = ReadRunCameras(o.out / "cameras.json");
  ASSERT_EQ(cameras.frames.size(), 12u);
  for (const RunFrameCamera& c : cameras.frames) EXPECT_TRUE(std::isfinite(c.network.fx) && c.network.fx > 0) << c.index;
  EXPECT_EQ(cameras.frames[5].network.fx, cameras.frames[4].network.fx);
  EXPECT_FALSE(cameras.frames[0].keyframe);
  EXPECT_FALSE(cameras.frames[5].keyframe);
  const std::vector<ColoredPoint> cloud = ReadPly(o.out / "points.ply");
  EXPECT_GT(cloud.size(), 0u);
  for (const ColoredPoint& p : cloud) ASSERT_TRUE(p.position.allFinite());
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace scal3r
