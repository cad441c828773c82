// The committed demonstration models (models/scal3r-synth.safetensors and its loop model
// scal3r-synth-loop.safetensors) as a user meets them: their metadata, `scal3r run` without
// --weights on a few rendered frames of held-out worlds (seeds never used in training), finite
// outputs, their depth within a loose bound of the rendered truth and better than a flat
// prediction, loop closure on by default, and the loop model's recall on a held-out revisit above
// a thumbnail baseline.
// CI never trains; this loads the file from the source tree, and is skipped (visibly) while
// models/ has no model.
#include <algorithm>
#include <cmath>
#include <fstream>

#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/io/checkpoint.h"
#include "scal3r/io/npy.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

const std::filesystem::path kModel = std::filesystem::path(SCAL3R_SOURCE_DIR) / "models" / "scal3r-synth.safetensors";
const std::filesystem::path kLoopModel =
    std::filesystem::path(SCAL3R_SOURCE_DIR) / "models" / "scal3r-synth-loop.safetensors";

class EmbeddedModelTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!std::filesystem::is_regular_file(kModel)) {
      GTEST_SKIP() << kModel << " is not committed yet (models/README.md): nothing to check";
    }
    dir_ = testing::MakeTempDir("embedded_model");
  }
  void TearDown() override {
    if (!dir_.empty()) std::filesystem::remove_all(dir_);
  }
  std::filesystem::path dir_;
};

TEST_F(EmbeddedModelTest, MetadataNamesItsArchitectureAndInput) {
  ASSERT_TRUE(std::filesystem::is_regular_file(kModel)) << kModel << " is part of the repository";
  EXPECT_LT(std::filesystem::file_size(kModel), 25u * 1000 * 1000);
  const Checkpoint c = LoadCheckpoint(kModel);
  std::map<std::string, std::string> meta(c.metadata.begin(), c.metadata.end());
  ASSERT_TRUE(meta.count("model"));
  EXPECT_NE(meta["model"].find("relative_pose"), std::string::npos) << meta["model"];
  EXPECT_NE(meta["model"].find("pose_head=True"), std::string::npos) << meta["model"];
  EXPECT_EQ(meta["scal3r_input"], "128x96");
  EXPECT_EQ(meta["scal3r_min_confidence"], "0");
  for (const auto& t : c.tensors) EXPECT_EQ(DTypeName(t.view.dtype), "float16") << t.key;
}

struct DepthScore {
  double abs_rel = 0.0, flat_abs_rel = 0.0;
  int frames = 0;
};

// Median-scaled AbsRel of the run's depth maps against the rendered depth (sky and invalid pixels
// excluded), and that of a flat prediction (the GT median everywhere).
DepthScore ScoreDepth(const std::filesystem::path& data, const std::filesystem::path& run, int frames) {
  DepthScore s;
  for (int i = 0; i < frames; ++i) {
    char stem[32];
    std::snprintf(stem, sizeof(stem), "%06d", i);
    const NpyArray gt = ReadNpy(data / "depth_left" / (std::string(stem) + "_left_depth.npy"));
    const NpyArray pred = ReadNpy(run / "maps" / (std::string(stem) + "_left_depth.npy"));
    EXPECT_EQ(gt.shape, pred.shape);
    std::vector<double> g, p;
    for (size_t k = 0; k < gt.values.size() && k < pred.values.size(); ++k) {
      const double d = gt.values[k], e = pred.values[k];
      EXPECT_TRUE(std::isfinite(e)) << "non-finite depth in frame " << i;
      if (d > 0 && d < 1000) {
        g.push_back(d);
        p.push_back(std::max(e, 1e-6));
      }
    }
    if (g.empty()) continue;
    auto median = [](std::vector<double> v) {
      std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
      return v[v.size() / 2];
    };
    const double mg = median(g), scale = mg / median(p);
    double a = 0, f = 0;
    for (size_t k = 0; k < g.size(); ++k) {
      a += std::abs(p[k] * scale - g[k]) / g[k];
      f += std::abs(mg - g[k]) / g[k];
    }
    s.abs_rel += a / static_cast<double>(g.size());
    s.flat_abs_rel += f / static_cast<double>(g.size());
    ++s.frames;
  }
  if (s.frames > 0) {
    s.abs_rel /= s.frames;
    s.flat_abs_rel /= s.frames;
  }
  return s;
}

DepthScore RenderAndRun(const std::filesystem::path& dir, const std::string& world, const std::string& seed, int frames,
                        nlohmann::json* run_options) {
  const auto data = dir / (world + "_data"), run = dir / (world + "_run");
  auto r = testing::RunScal3r({"synth", "--world", world, "--seed", seed, "--frames", std::to_string(frames), "--size",
                               "128x96", "--layout", "tartanair", "--out", data.string()}, dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  ::unsetenv("SCAL3R_MODELS");
  r = testing::RunScal3r({"run", "--input", (data / "image_left").string(), "--out", run.string(), "--save-maps",
                          "--threads", "2"}, dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("embedded demonstration model"), std::string::npos) << r.err;
  *run_options = nlohmann::json::parse(ReadFileToString(run / "run.json")).at("options");
  // The focal estimated from the self point maps (cameras.json) against the renderer's
  // (intrinsics.txt: fx fy cx cy w h): 87.6 / 88.4 vs 83.4 on 2001 / 2002.
  std::istringstream truth(ReadFileToString(data / "intrinsics.txt"));
  double fx = 0;
  truth >> fx;
  const nlohmann::json cameras = nlohmann::json::parse(ReadFileToString(run / "cameras.json"));
  EXPECT_EQ(cameras.at("frames").size(), static_cast<size_t>(frames));
  EXPECT_NEAR(cameras.at("sequence").at("original").at("fx").get<double>() / fx, 1.0, 0.1) << world;
  return ScoreDepth(data, run, frames);
}

// --precision bf16 (oneDNN autocast): the same run as float32 within a small fraction of the
// trajectory's extent, the precision recorded; fp16 on the CPU is bad input.
TEST_F(EmbeddedModelTest, Bf16RunsFollowTheFloat32Trajectory) {
  Trajectory t[2];
  const char* precisions[2] = {"fp32", "bf16"};
  for (int p = 0; p < 2; ++p) {
    const auto out = dir_ / precisions[p];
    const auto r = testing::RunScal3r({"run", "--input", "synth:indoor?seed=2001&frames=12&fps=10", "--out",
                                       out.string(), "--precision", precisions[p], "--sync-global-solves",
                                       "--threads", "2"},
                                      dir_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(nlohmann::json::parse(ReadFileToString(out / "run.json"))["options"]["precision"], precisions[p]);
    t[p] = ReadTumTrajectory(out / "trajectory.tum");
  }
  ASSERT_EQ(t[0].size(), 12u);
  ASSERT_EQ(t[1].size(), 12u);
  double extent = 0, worst = 0;
  for (size_t i = 0; i < 12; ++i) {
    const Eigen::Vector3d a = t[0].world_from_cam[i].topRightCorner<3, 1>();
    extent = std::max(extent, a.norm());
    worst = std::max(worst, (t[1].world_from_cam[i].topRightCorner<3, 1>() - a).norm());
  }
  EXPECT_GT(extent, 0.0);
  EXPECT_GT(worst, 0.0) << "bf16 changed nothing: did it run in float32?";
  EXPECT_LT(worst, 0.05 * extent) << worst << " vs extent " << extent;
  const auto r = testing::RunScal3r({"run", "--input", "synth:indoor?frames=2", "--out", (dir_ / "half").string(),
                                     "--precision", "fp16"},
                                    dir_);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("fp16 needs a CUDA device"), std::string::npos) << r.err;
}

// The default run drops what no later view reads and spools the keyframes' points and the
// per-frame records to the run folder; --keep-all-state holds everything (the earlier behaviour):
// the outputs are the same bytes, and no spool file is left.
TEST_F(EmbeddedModelTest, KeepAllStateGivesTheSameOutputs) {
  const char* modes[2] = {"bounded", "keep_all"};
  for (int m = 0; m < 2; ++m) {
    std::vector<std::string> args = {"run", "--input", "synth:indoor?seed=1001&frames=80&fps=10", "--out",
                                     (dir_ / modes[m]).string(), "--sync-global-solves", "--threads", "2",
                                     "--reset-interval", "30"};
    if (m == 1) args.push_back("--keep-all-state");
    const auto r = testing::RunScal3r(args, dir_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  for (const char* f : {"trajectory.tum", "keyframes.txt", "points.ply", "cameras.json"}) {
    const std::string a = ReadFileToString(dir_ / "bounded" / f), b = ReadFileToString(dir_ / "keep_all" / f);
    EXPECT_FALSE(a.empty()) << f;
    EXPECT_TRUE(a == b) << f << " differs";
  }
  const auto a = nlohmann::json::parse(ReadFileToString(dir_ / "bounded" / "run.json"));
  const auto b = nlohmann::json::parse(ReadFileToString(dir_ / "keep_all" / "run.json"));
  EXPECT_FALSE(a["options"]["keep_all_state"].get<bool>());
  EXPECT_TRUE(b["options"]["keep_all_state"].get<bool>());
  ASSERT_EQ(a["frames"].size(), b["frames"].size());
  EXPECT_GT(a["frames"].size(), 80u);  // + the overlap views of the resets
  for (size_t i = 0; i < a["frames"].size(); ++i) {
    for (const char* k : {"view", "frame", "keyframe", "loops"}) EXPECT_EQ(a["frames"][i][k], b["frames"][i][k]) << i << k;
  }
  EXPECT_GT(a["summary"]["keyframes"].get<int>(), 2);
  // Shorter than --pgo-full-views: every view stays in the pose graph.
  EXPECT_EQ(a["summary"]["pose_graph_views"], a["summary"]["views"]);
  EXPECT_EQ(a["summary"]["pose_graph_factors"], b["summary"]["pose_graph_factors"]);
  EXPECT_GT(a["summary"]["points"].get<int>(), 0);
  for (const char* m : modes) {
    for (const char* spool : {".points.spool", ".frames.spool"}) {
      EXPECT_FALSE(std::filesystem::exists(dir_ / m / spool)) << m << "/" << spool;
    }
  }
}

// TTT3R's state update (nn/state_update.h; parity in nn/ttt3r_parity_test) through `scal3r run`:
// recorded in run.json, a different but sane trajectory, and its flags refused without it.
TEST_F(EmbeddedModelTest, Ttt3rStateUpdateRunsAndIsRecorded) {
  Trajectory t[3];
  const std::vector<std::vector<std::string>> extra = {
      {}, {"--state-update", "ttt3r"}, {"--state-update", "ttt3r", "--ttt3r-mode", "delta", "--ttt3r-bias", "-1"}};
  for (size_t k = 0; k < extra.size(); ++k) {
    const auto out = dir_ / ("state" + std::to_string(k));
    std::vector<std::string> args = {"run", "--input", "synth:indoor?seed=2001&frames=12&fps=10", "--out",
                                     out.string(), "--sync-global-solves", "--threads", "2"};
    args.insert(args.end(), extra[k].begin(), extra[k].end());
    const auto r = testing::RunScal3r(args, dir_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto options = nlohmann::json::parse(ReadFileToString(out / "run.json"))["options"];
    EXPECT_EQ(options["state_update"], k == 0 ? "cut3r" : "ttt3r");
    EXPECT_EQ(options["ttt3r_mode"], k == 2 ? "delta" : "attn");
    EXPECT_DOUBLE_EQ(options["ttt3r_bias"].get<double>(), k == 2 ? -1.0 : 0.0);
    t[k] = ReadTumTrajectory(out / "trajectory.tum");
    ASSERT_EQ(t[k].size(), 12u);
  }
  for (size_t k = 1; k < 3; ++k) {
    double extent = 0, moved = 0;
    for (size_t i = 0; i < 12; ++i) {
      const Eigen::Vector3d a = t[0].world_from_cam[i].topRightCorner<3, 1>();
      const Eigen::Vector3d b = t[k].world_from_cam[i].topRightCorner<3, 1>();
      ASSERT_TRUE(b.allFinite());
      extent = std::max(extent, a.norm());
      moved = std::max(moved, (b - a).norm());
    }
    EXPECT_GT(moved, 1e-6 * extent) << "run " << k << ": the TTT3R update changed nothing";
    EXPECT_LT(moved, 2.0 * extent) << "run " << k;
  }
  const auto r = testing::RunScal3r({"run", "--input", "synth:indoor?frames=2", "--out", (dir_ / "bad").string(),
                                     "--ttt3r-bias", "1"},
                                    dir_);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("--ttt3r-bias applies with --state-update ttt3r only"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "bad"));
}

struct HeldOutWorld {
  const char* world;
  const char* seed;
  // The street's depth beats a flat prediction by far (AbsRel 0.23 vs 0.90 on held-out 1002); in
  // rooms the model is not yet better than flat on every view (held-out 1001: 0.27 vs 0.29, and
  // the first frames of 2001 face a wall: models/README.md), so there only the loose bound holds.
  bool beats_flat;
};

class EmbeddedModelWorldTest : public EmbeddedModelTest, public ::testing::WithParamInterface<HeldOutWorld> {};

TEST_P(EmbeddedModelWorldTest, RunsWithoutWeightsWithinTheDepthBound) {
  nlohmann::json options;
  const DepthScore score = RenderAndRun(dir_, GetParam().world, GetParam().seed, 8, &options);
  EXPECT_EQ(score.frames, 8);
  EXPECT_LT(score.abs_rel, 0.35);
  if (GetParam().beats_flat) {
    EXPECT_LT(score.abs_rel, score.flat_abs_rel) << score.abs_rel << " vs flat " << score.flat_abs_rel;
  }
  EXPECT_EQ(options.at("network_input").get<std::string>(), "128x96");
  // The embedded loop model comes with it.
  EXPECT_EQ(options.at("loop_closure").get<bool>(), std::filesystem::is_regular_file(kLoopModel));
  // Its confidences saturate at 1 (not the reference's scale): the file sets the thresholds to 0.
  EXPECT_EQ(options.at("keyframe_min_confidence").get<double>(), 0.0);
}

INSTANTIATE_TEST_SUITE_P(HeldOut, EmbeddedModelWorldTest,
                         ::testing::Values(HeldOutWorld{"indoor", "2001", false}, HeldOutWorld{"outdoor", "2002", true}),
                         [](const auto& info) { return std::string(info.param.world); });

TEST_F(EmbeddedModelTest, LoopModelNamesItsInputAndThresholdAndFindsAHeldOutRevisit) {
  if (!std::filesystem::is_regular_file(kLoopModel)) GTEST_SKIP() << kLoopModel << " is not committed yet";
  EXPECT_LT(std::filesystem::file_size(kLoopModel), 25u * 1000 * 1000);
  const Checkpoint c = LoadCheckpoint(kLoopModel);
  std::map<std::string, std::string> meta(c.metadata.begin(), c.metadata.end());
  EXPECT_EQ(meta["scal3r_loop_input"], "112");
  const double threshold = std::stod(meta.at("scal3r_loop_threshold"));
  EXPECT_GT(threshold, 0.0);
  EXPECT_LT(threshold, 1.0);
  // A held-out ring (seed never used in training) lapped once: recall@1 over its revisits.
  const auto data = dir_ / "loop_data";
  auto r = testing::RunScal3r({"synth", "--world", "indoor", "--seed", "2003", "--frames", "700", "--fps", "10",
                               "--size", "128x96", "--layout", "tartanair", "--out", data.string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = testing::RunScal3r({"train-loop", "--eval-only", "--init", kLoopModel.string(), "--val-data", data.string(),
                          "--val-gap", "100", "--out", (dir_ / "loop_eval").string(), "--threads", "2"}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto eval = nlohmann::json::parse(ReadFileToString(dir_ / "loop_eval" / "eval.json"));
  EXPECT_GT(eval.at("salad").at("queries").get<int>(), 10);
  EXPECT_GT(eval.at("salad").at("recall1").get<double>(), 0.8) << eval.dump();
  EXPECT_GE(eval.at("salad").at("recall1").get<double>(), eval.at("thumbnail").at("recall1").get<double>()) << eval.dump();
}

}  // namespace
}  // namespace scal3r
