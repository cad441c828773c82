// Keyframe decisions and overlap scores of the reference's streaming loop on
// $SCAL3R_PIPELINE_FIXTURE (default ../shared/fixtures/cut3r_tiny_pipeline), replayed from the
// recorded per-view point maps, poses and buffers (so no network is needed). Parameters come from
// summary.json; both the default and the keyframe-gated runs are checked.
#include <cmath>
#include <fstream>
#include <limits>
#include <map>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/io/checkpoint.h"
#include "scal3r/mapping/keyframe_selector.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

std::filesystem::path FixtureDir() {
  return testing::DataDir("SCAL3R_PIPELINE_FIXTURE", "fixtures/cut3r_tiny_pipeline");
}

void ReplayRun(const std::filesystem::path& outputs, const nlohmann::json& params) {
  const Checkpoint run = LoadCheckpoint(outputs);
  const auto view_of = [&](const std::string& key) -> const TensorView& {
    const CheckpointTensor* t = run.FindTensor(key);
    if (t == nullptr) throw std::runtime_error("fixture lacks " + key);
    return t->view;
  };
  KeyframeSelectorOptions options;
  options.num_init_frames = params.at("num_init_frames").get<int>();
  options.overlap_threshold = params.at("keyframe_overlap_thr").get<double>();
  options.overlap_percentile = params.at("overlap_percentile").get<double>();
  options.min_confidence = params.at("min_conf_keyframe").get<double>();
  options.depth_normalize = params.at("depth_normalize").get<bool>();
  options.quadrant_divider = params.at("quadrant_divider").get<int>();
  KeyframeSelector selector(options);
  const int num_views = params.at("num_views").get<int>();
  std::vector<frame_t> previous_buffer;
  int keyframes = 0;
  for (int i = 0; i < num_views; ++i) {
    SCOPED_TRACE("view " + std::to_string(i));
    const std::string v = "v" + std::to_string(i) + ".";
    const TensorView& pts = view_of(v + "pts3d_self_sub4");
    const TensorView& conf = view_of(v + "conf_self_sub4");
    std::vector<Eigen::Vector3f> points;
    std::vector<float> confidence;
    for (int64_t k = 0; k < conf.numel(); ++k) {
      points.emplace_back(static_cast<float>(pts.ElementAsDouble(3 * k)), static_cast<float>(pts.ElementAsDouble(3 * k + 1)),
                          static_cast<float>(pts.ElementAsDouble(3 * k + 2)));
      confidence.push_back(static_cast<float>(conf.ElementAsDouble(k)));
    }
    Eigen::Matrix4d c2w;
    const TensorView& pose = view_of(v + "online_pgo_c2w");
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) c2w(r, c) = pose.ElementAsDouble(4 * r + c);
    }
    const double median = view_of(v + "median_conf_self").ElementAsDouble(0);
    const KeyframeDecision d =
        selector.Process(i, points, confidence, Rigid3d::FromMatrix(c2w), median, previous_buffer);
    EXPECT_EQ(d.is_keyframe, view_of(v + "is_keyframe").ElementAsDouble(0) != 0.0);
    EXPECT_EQ(d.num_points, static_cast<int64_t>(view_of(v + "num_points").ElementAsDouble(0)));
    const double expected = view_of(v + "overlap_score").ElementAsDouble(0);
    if (std::isnan(expected)) {
      EXPECT_TRUE(std::isnan(d.overlap_score));
    } else if (expected >= std::numeric_limits<double>::max()) {
      EXPECT_GE(d.overlap_score, std::numeric_limits<double>::max());
    } else {
      EXPECT_NEAR(d.overlap_score, expected, 1e-4 * std::abs(expected) + 1e-6);
    }
    keyframes += d.is_keyframe ? 1 : 0;
    previous_buffer.clear();
    const TensorView& buffer = view_of(v + "buffer_after_pruning");
    for (int64_t k = 0; k < buffer.numel(); ++k) previous_buffer.push_back(static_cast<frame_t>(buffer.ElementAsDouble(k)));
  }
  EXPECT_EQ(keyframes, static_cast<int>(view_of("keyframes").numel()));
}

TEST(KeyframePipelineParity, DefaultAndGatedRuns) {
  const auto dir = FixtureDir();
  SCAL3R_SKIP_IF_MISSING(dir / "summary.json");
  std::ifstream in(dir / "summary.json");
  const nlohmann::json summary = nlohmann::json::parse(in);
  for (const char* file : {"outputs.pth", "outputs_kfgate.pth", "outputs_modelA.pth"}) {
    SCOPED_TRACE(file);
    if (std::filesystem::exists(dir / file)) ReplayRun(dir / file, summary.at("params"));
  }
}

TEST(KeyframeSelector, InitFramesAndOverlap) {
  KeyframeSelectorOptions options;
  options.num_init_frames = 1;
  KeyframeSelector selector(options);
  std::vector<Eigen::Vector3f> plane;
  std::vector<float> conf;
  for (int y = 0; y < 10; ++y) {
    for (int x = 0; x < 10; ++x) {
      plane.emplace_back(0.1f * x, 0.1f * y, 2.0f);
      conf.push_back(2.0f);
    }
  }
  EXPECT_TRUE(selector.Process(0, plane, conf, Rigid3d(), 2.0, {}).is_keyframe);
  // The same view again overlaps completely: score 0, not a keyframe.
  const KeyframeDecision same = selector.Process(1, plane, conf, Rigid3d(), 2.0, {0});
  EXPECT_FALSE(same.is_keyframe);
  EXPECT_NEAR(same.overlap_score, 0.0, 1e-12);
  EXPECT_EQ(same.num_points, 100);
  // Moved far away: no overlap, a keyframe (unless the confidence is too low).
  const Rigid3d far(SO3d(), Eigen::Vector3d(50, 0, 0));
  EXPECT_FALSE(selector.Process(2, plane, conf, far, 1.1, {0}).is_keyframe);
  EXPECT_TRUE(selector.Process(3, plane, conf, far, 2.0, {0}).is_keyframe);
  EXPECT_EQ(LowerMedian({4.f, 1.f, 3.f, 2.f}), 2.0);
}

}  // namespace
}  // namespace scal3r
