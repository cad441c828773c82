// The whole streaming loop against the reference on $SCAL3R_PIPELINE_FIXTURE (default
// ../shared/fixtures/cut3r_tiny_pipeline): the tiny model on the recorded 42 views, with the
// callback parameters of summary.json, PGO off as in the fixture. Per view: the references in
// model order, the keyframe decision, the overlap score, the relative poses and the chained pose;
// the final keyframe set. Both the default run and the keyframe-gated run.
#include <cmath>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/io/checkpoint.h"
#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/pipeline/online_pipeline.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

std::filesystem::path FixtureDir() {
  return testing::DataDir("SCAL3R_PIPELINE_FIXTURE", "fixtures/cut3r_tiny_pipeline");
}

void RunAndCompare(const std::string& outputs_file, OnlinePipelineOptions::Gate gate) {
  const auto dir = FixtureDir();
  std::ifstream in(dir / "summary.json");
  const nlohmann::json params = nlohmann::json::parse(in).at("params");
  torch::set_num_threads(2);
  nn::LoadedCut3r loaded = nn::LoadCut3r(dir / "model.pth");
  const std::map<std::string, torch::Tensor> seq = nn::LoadTensorMap(dir / "sequence.pth");
  const std::map<std::string, torch::Tensor> ref = nn::LoadTensorMap(dir / outputs_file);

  OnlinePipelineOptions options;
  options.buffer.kf_window = params.at("kf_window").get<int>();
  options.buffer.nkf_buffer_size = params.at("nkf_buffer_size").get<int>();
  options.buffer.max_ref_frames = params.at("max_ref_frames").get<int>();
  options.keyframes.num_init_frames = params.at("num_init_frames").get<int>();
  options.keyframes.overlap_threshold = params.at("keyframe_overlap_thr").get<double>();
  options.keyframes.overlap_percentile = params.at("overlap_percentile").get<double>();
  options.keyframes.min_confidence = params.at("min_conf_keyframe").get<double>();
  options.keyframes.depth_normalize = params.at("depth_normalize").get<bool>();
  options.keyframes.quadrant_divider = params.at("quadrant_divider").get<int>();
  options.subsample = params.at("kf_x_subsamp").get<int>();
  options.enable_pgo = false;  // the fixture's reference ran without gtsam
  options.gate = gate;
  const int64_t num_views = seq.at("frames").size(0);
  OnlinePipeline pipeline(loaded.model, options, num_views);
  for (int64_t i = 0; i < num_views; ++i) {
    SCOPED_TRACE("view " + std::to_string(i));
    const std::string v = "v" + std::to_string(i) + ".";
    const ViewResult r = pipeline.ProcessView(seq.at("frames")[i], seq.at("reset")[i].item<bool>(),
                                              seq.at("update")[i].item<bool>());
    const torch::Tensor ids = ref.at(v + "ref_frame_indices");
    ASSERT_EQ(static_cast<int64_t>(r.references.model_order.size()), ids.size(0));
    for (int64_t k = 0; k < ids.size(0); ++k) EXPECT_EQ(r.references.model_order[static_cast<size_t>(k)], ids[k].item<int64_t>());
    EXPECT_EQ(r.keyframe.is_keyframe, ref.at(v + "is_keyframe").item<bool>());
    const double score = ref.at(v + "overlap_score").item<double>();
    if (std::isnan(score)) {
      EXPECT_TRUE(std::isnan(r.keyframe.overlap_score));
    } else if (score < 1e300) {
      EXPECT_NEAR(r.keyframe.overlap_score, score, 1e-4 * std::abs(score) + 1e-5);
    }
    if (ids.size(0) > 0) {
      const torch::Tensor expected = ref.at(v + "relative_poses");
      const torch::Tensor ours = r.frame.relative_poses[0];
      EXPECT_LE(((ours - expected).abs() - (1e-4 + 1e-4 * expected.abs())).max().item<double>(), 0.0);
    }
    const torch::Tensor chain = ref.at(v + "chain_c2w").to(torch::kFloat64);
    const Eigen::Matrix4d ours = r.chain_world_from_cam.ToMatrix();
    double diff = 0.0;
    for (int a = 0; a < 4; ++a) {
      for (int b = 0; b < 4; ++b) diff = std::max(diff, std::abs(ours(a, b) - chain[a][b].item<double>()));
    }
    EXPECT_LT(diff, 1e-4) << "chained pose";
  }
  const torch::Tensor keyframes = ref.at("keyframes");
  std::vector<frame_t> expected_kf;
  for (int64_t k = 0; k < keyframes.size(0); ++k) expected_kf.push_back(keyframes[k].item<int64_t>());
  EXPECT_EQ(std::vector<frame_t>(pipeline.keyframes().begin(), pipeline.keyframes().end()), expected_kf);
}

TEST(PipelineParity, DefaultRun) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "summary.json");
  RunAndCompare("outputs.pth", OnlinePipelineOptions::Gate::kAuto);
}

TEST(PipelineParity, KeyframeGatedRun) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "summary.json");
  RunAndCompare("outputs_kfgate.pth", OnlinePipelineOptions::Gate::kOn);
}

}  // namespace
}  // namespace scal3r
