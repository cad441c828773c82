// `scal3r synth` as a user runs it: a TUM-layout folder, regeneration from world.json, bad input
// (exit 2 naming the value), and a synthetic sequence streamed into `scal3r run` (tiny fixture
// model, $SCAL3R_CUT3R_FIXTURE) and scored by `scal3r eval` against the ground truth it wrote.
#include <cstdlib>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

class SynthCliTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::MakeTempDir("synth_cli"); }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
};

int CountLines(const std::filesystem::path& path, bool skip_comments = true) {
  std::ifstream in(path);
  std::string line;
  int n = 0;
  while (std::getline(in, line)) n += !line.empty() && !(skip_comments && line[0] == '#');
  return n;
}

TEST_F(SynthCliTest, TumLayoutAndRegeneration) {
  const auto out = dir_ / "tum";
  auto r = testing::RunScal3r({"synth", "--world", "outdoor", "--seed", "4", "--frames", "12", "--size", "64x48",
                               "--layout", "tum", "--out", out.string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("12/12"), std::string::npos) << r.err;  // progress
  EXPECT_EQ(CountLines(out / "rgb.txt"), 12);
  EXPECT_EQ(CountLines(out / "depth.txt"), 12);
  EXPECT_EQ(CountLines(out / "groundtruth.txt"), 12);
  EXPECT_TRUE(std::filesystem::is_regular_file(out / "rgb" / "1.100000.png"));
  EXPECT_TRUE(std::filesystem::is_regular_file(out / "depth" / "1.100000.png"));
  EXPECT_EQ(CountLines(out / "intrinsics.txt"), 1);
  EXPECT_TRUE(std::filesystem::is_regular_file(out / "revisits.txt"));
  const auto world = nlohmann::json::parse(ReadFileToString(out / "world.json"));
  EXPECT_EQ(world.at("seed").get<int>(), 4);
  EXPECT_EQ(world.at("route").get<std::string>(), "figure8");
  // The folder regenerates bit for bit from its world.json.
  const auto again = dir_ / "again";
  r = testing::RunScal3r({"synth", "--config", (out / "world.json").string(), "--out", again.string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* f : {"rgb/0.000000.png", "rgb/1.100000.png", "depth/0.500000.png", "groundtruth.txt"}) {
    EXPECT_EQ(ReadFileToString(out / f), ReadFileToString(again / f)) << f;
  }
}

TEST_F(SynthCliTest, BadInputIsNamed) {
  auto r = testing::RunScal3r({"synth", "--size", "64by48", "--out", (dir_ / "x").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("64by48"), std::string::npos) << r.err;
  r = testing::RunScal3r({"synth", "--world", "indoor", "--route", "figure8", "--out", (dir_ / "y").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("figure8"), std::string::npos) << r.err;
  r = testing::RunScal3r({"synth", "--config", (dir_ / "missing.json").string(), "--out", (dir_ / "z").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("missing.json"), std::string::npos) << r.err;
  r = testing::RunScal3r({"synth", "--world", "cave", "--out", (dir_ / "w").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
}

TEST_F(SynthCliTest, TartanAirLayoutTrainsUnchanged) {
  const auto weights = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
  SCAL3R_SKIP_IF_MISSING(weights);
  const auto data = dir_ / "tartanair";
  auto r = testing::RunScal3r({"synth", "--world", "indoor", "--seed", "6", "--frames", "16", "--size", "96x64",
                               "--layout", "tartanair", "--out", data.string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = testing::RunScal3r({"train", "--data", data.string(), "--init", weights.string(), "--out", (dir_ / "train").string(),
                          "--resolution", "64x48", "--batch", "2", "--samples-per-epoch", "4", "--epochs", "1",
                          "--warmup-epochs", "1", "--no-augment", "--threads", "2", "--workers", "1"}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(std::filesystem::is_regular_file(dir_ / "train" / "model.safetensors"));
  const auto report = nlohmann::json::parse(ReadFileToString(dir_ / "train" / "train.json"));
  EXPECT_TRUE(report.dump().find("nan") == std::string::npos) << report.dump();
}

// The embedded model's recipe end to end on a clone without ../shared: a backbone from scratch on
// synthetic worlds (validated on a held-out one), resumed, then the relative-pose stage on the
// frozen result, `scal3r run` with the trained file, its float16 copy found as the embedded model
// by `scal3r run` and `scal3r demo`, and a missing embedded model named.
TEST_F(SynthCliTest, BackboneFromScratchThenRelposeThenRun) {
  const auto data = dir_ / "train_world", val = dir_ / "val_world";
  auto r = testing::RunScal3r({"synth", "--world", "indoor", "--seed", "3", "--frames", "24", "--size", "96x64",
                               "--layout", "tartanair", "--out", data.string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = testing::RunScal3r({"synth", "--world", "outdoor", "--seed", "4", "--frames", "12", "--size", "96x64",
                          "--layout", "tartanair", "--out", val.string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string tiny =
      "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=16, state_pe='2d', pos_embed='RoPE100', rgb_head=False, "
      "pose_head=True, head_type='linear', output_mode='pts3d+pose', enc_embed_dim=32, enc_depth=2, enc_num_heads=2, "
      "dec_embed_dim=32, dec_depth=2, dec_num_heads=2, state_dec_num_heads=2, local_mem_size=8, ray_enc_depth=0, "
      "patch_size=8))";
  const auto bb = dir_ / "backbone";
  const std::vector<std::string> common = {"--data", data.string(), "--val-data", val.string(), "--val-batches", "1",
                                           "--resolution", "64x48", "--batch", "2", "--samples-per-epoch", "8",
                                           "--epochs", "2", "--warmup-epochs", "0.5", "--lr", "1e-3", "--threads", "2",
                                           "--workers", "1", "--seed", "5"};
  auto args = std::vector<std::string>{"train", "--stage", "backbone", "--model", tiny, "--out", bb.string(),
                                       "--max-steps", "3"};
  args.insert(args.end(), common.begin(), common.end());
  r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("validation depth AbsRel"), std::string::npos) << r.out;
  args = {"train", "--stage", "backbone", "--resume", "--out", bb.string(), "--max-steps", "5"};
  args.insert(args.end(), common.begin(), common.end());
  r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto report = nlohmann::json::parse(ReadFileToString(bb / "train.json"));
  EXPECT_EQ(report.at("summary").at("steps").get<int>(), 5);
  EXPECT_EQ(report.at("summary").at("steps_this_run").get<int>(), 2);
  const auto eval = report.at("summary").at("final_eval");
  EXPECT_GT(eval.at("abs_rel").get<double>(), 0.0);
  EXPECT_GT(eval.at("delta1").get<double>(), 0.0);
  EXPECT_LE(eval.at("delta1").get<double>(), 1.0);
  EXPECT_EQ(report.at("model_string").get<std::string>(), tiny);
  // log.jsonl: 5 steps with the backbone's terms, and validations before, after the first run and at the end.
  int steps = 0, evals = 0;
  std::ifstream log(bb / "log.jsonl");
  for (std::string line; std::getline(log, line);) {
    const auto j = nlohmann::json::parse(line);
    if (j.contains("eval")) {
      ++evals;
    } else {
      ++steps;
      EXPECT_TRUE(j.contains("points") && j.contains("pose")) << line;
    }
  }
  EXPECT_EQ(steps, 5);
  EXPECT_EQ(evals, 3);
  // --eval-only re-scores the trained file on the same validation batches: the same figures, nothing trained.
  args = {"train", "--stage", "backbone", "--init", (bb / "model.safetensors").string(), "--eval-only", "--out",
          (dir_ / "eval_only").string()};
  args.insert(args.end(), common.begin(), common.end());
  r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto eval_only = nlohmann::json::parse(ReadFileToString(dir_ / "eval_only" / "eval.json")).at("eval");
  EXPECT_NEAR(eval_only.at("abs_rel").get<double>(), eval.at("abs_rel").get<double>(), 1e-9);
  EXPECT_NEAR(eval_only.at("loss").get<double>(), eval.at("loss").get<double>(), 1e-6);
  EXPECT_FALSE(std::filesystem::exists(dir_ / "eval_only" / "checkpoint.safetensors"));
  // A relpose checkpoint cannot be resumed as a backbone one and vice versa.
  args = {"train", "--stage", "relpose", "--resume", "--out", bb.string(), "--max-steps", "6"};
  args.insert(args.end(), common.begin(), common.end());
  r = testing::RunScal3r(args, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--stage backbone checkpoint"), std::string::npos) << r.err;
  // The relative-pose stage on the frozen backbone, then a run with the result.
  const auto rp = dir_ / "relpose";
  args = {"train", "--stage", "relpose", "--init", (bb / "model.safetensors").string(), "--out", rp.string(),
          "--max-steps", "2"};
  args.insert(args.end(), common.begin(), common.end());
  r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = testing::RunScal3r({"run", "--input", "synth:indoor?seed=9&frames=6&size=96x64", "--weights",
                          (rp / "model.safetensors").string(), "--size", "224", "--out", (dir_ / "run").string(),
                          "--threads", "2"}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(CountLines(dir_ / "run" / "trajectory.tum"), 6);
  // The trained file carries its input size: without --size, frames are resized to 64x48.
  r = testing::RunScal3r({"run", "--input", "synth:indoor?seed=9&frames=4&size=96x64", "--weights",
                          (rp / "model.safetensors").string(), "--out", (dir_ / "run_native").string(), "--threads", "2"},
                         dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(ReadFileToString(dir_ / "run_native" / "run.json"))
                .at("options").at("network_input").get<std::string>(), "64x48");
  // The loop descriptor from scratch on the same worlds (train-loop), resumed, re-scored.
  const auto loop = dir_ / "loop";
  const std::vector<std::string> loop_common = {"--data", data.string(), "--val-data", val.string(), "--model",
                                                "loop-d64", "--places", "4", "--images-per-place", "3",
                                                "--frame-stride", "1", "--val-gap", "4", "--save-every", "2",
                                                "--threads", "2", "--seed", "3"};
  args = {"train-loop", "--out", loop.string(), "--steps", "4", "--max-minutes", "0"};
  args.insert(args.end(), loop_common.begin(), loop_common.end());
  r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("recall@1"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("4/4"), std::string::npos) << r.err;  // progress
  // A 2-step resume of a 6-step schedule.
  args = {"train-loop", "--out", loop.string(), "--steps", "6", "--resume"};
  args.insert(args.end(), loop_common.begin(), loop_common.end());
  r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto loop_report = nlohmann::json::parse(ReadFileToString(loop / "train.json"));
  EXPECT_EQ(loop_report.at("steps").get<int>(), 6);
  EXPECT_EQ(loop_report.at("steps_this_run").get<int>(), 2);
  const double threshold = loop_report.at("threshold").get<double>();
  EXPECT_GE(threshold, -1.0);
  EXPECT_LE(threshold, 1.0);
  for (const char* method : {"salad", "mean_tokens", "thumbnail"}) {
    const double r1 = loop_report.at("final_eval").at(method).at("recall1").get<double>();
    EXPECT_GE(r1, 0.0);
    EXPECT_LE(r1, loop_report.at("final_eval").at(method).at("recall5").get<double>() + 1e-12) << method;
  }
  args = {"train-loop", "--init", (loop / "model.safetensors").string(), "--eval-only", "--out",
          (dir_ / "loop_eval").string()};
  args.insert(args.end(), loop_common.begin(), loop_common.end());
  r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto loop_eval = nlohmann::json::parse(ReadFileToString(dir_ / "loop_eval" / "eval.json"));
  EXPECT_DOUBLE_EQ(loop_eval.at("salad").at("recall1").get<double>(),
                   loop_report.at("final_eval").at("salad").at("recall1").get<double>());
  EXPECT_NEAR(loop_eval.at("threshold").get<double>(), threshold, 1e-5);
  r = testing::RunScal3r({"train-loop", "--model", "loop-d100", "--data", data.string(), "--out",
                          (dir_ / "bad_loop").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("loop-d100"), std::string::npos) << r.err;
  // `scal3r run` reads the loop model's input size and calibrated threshold; --loop-threshold wins.
  r = testing::RunScal3r({"run", "--input", "synth:indoor?seed=9&frames=4&size=96x64", "--weights",
                          (rp / "model.safetensors").string(), "--loop-weights", (loop / "model.safetensors").string(),
                          "--out", (dir_ / "run_loop").string(), "--threads", "2"}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto run_options = nlohmann::json::parse(ReadFileToString(dir_ / "run_loop" / "run.json")).at("options");
  EXPECT_TRUE(run_options.at("loop_closure").get<bool>());
  EXPECT_EQ(run_options.at("descriptor_size").get<int>(), 112);
  EXPECT_NEAR(run_options.at("loop_threshold").get<double>(), threshold, 1e-5);
  r = testing::RunScal3r({"run", "--input", "synth:indoor?seed=9&frames=4&size=96x64", "--weights",
                          (rp / "model.safetensors").string(), "--loop-weights", (loop / "model.safetensors").string(),
                          "--loop-threshold", "0.5", "--relpose-gap-power", "1.5", "--out", (dir_ / "run_loop2").string(),
                          "--threads", "2"}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  run_options = nlohmann::json::parse(ReadFileToString(dir_ / "run_loop2" / "run.json")).at("options");
  EXPECT_DOUBLE_EQ(run_options.at("loop_threshold").get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(run_options.at("relpose_gap_power").get<double>(), 1.5);
  EXPECT_DOUBLE_EQ(nlohmann::json::parse(ReadFileToString(dir_ / "run_loop" / "run.json"))
                       .at("options").at("relpose_gap_power").get<double>(), 0.5);  // the reference's
  // Shipped as float16 under the embedded names, found through SCAL3R_MODELS by run and demo.
  const auto models = dir_ / "models";
  std::filesystem::create_directories(models);
  std::filesystem::copy_file(loop / "model.safetensors", models / "scal3r-synth-loop.safetensors");
  r = testing::RunScal3r({"checkpoint", "convert", (rp / "model.safetensors").string(),
                          (models / "scal3r-synth.safetensors").string(), "--dtype", "float16"}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_LT(std::filesystem::file_size(models / "scal3r-synth.safetensors"),
            std::filesystem::file_size(rp / "model.safetensors") * 6 / 10);
  ::setenv("SCAL3R_MODELS", models.c_str(), 1);
  r = testing::RunScal3r({"run", "--input", "synth:outdoor?seed=9&frames=4&size=96x64", "--out",
                          (dir_ / "run_embedded").string(), "--threads", "2"}, dir_);
  const auto no_loops = testing::RunScal3r({"run", "--input", "synth:outdoor?seed=9&frames=4&size=96x64",
                                            "--no-loop-closure", "--out", (dir_ / "run_no_loops").string(),
                                            "--threads", "2"}, dir_);
  const auto demo = testing::RunScal3r({"demo", "--frames", "10", "--out", (dir_ / "demo").string(), "--threads", "2",
                                        "--state-update", "both"}, dir_);
  ::setenv("SCAL3R_MODELS", (dir_ / "nowhere").c_str(), 1);
  const auto missing = testing::RunScal3r({"run", "--input", "synth:outdoor?seed=9&frames=4", "--out",
                                           (dir_ / "run_missing").string()}, dir_);
  ::unsetenv("SCAL3R_MODELS");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("embedded demonstration model"), std::string::npos) << r.err;
  EXPECT_EQ(CountLines(dir_ / "run_embedded" / "trajectory.tum"), 4);
  // The embedded loop model comes with the embedded model; --no-loop-closure leaves it out.
  EXPECT_TRUE(nlohmann::json::parse(ReadFileToString(dir_ / "run_embedded" / "run.json"))
                  .at("options").at("loop_closure").get<bool>());
  ASSERT_EQ(no_loops.exit_code, 0) << no_loops.err;
  EXPECT_FALSE(nlohmann::json::parse(ReadFileToString(dir_ / "run_no_loops" / "run.json"))
                   .at("options").at("loop_closure").get<bool>());
  ASSERT_EQ(demo.exit_code, 0) << demo.err;
  const auto demo_json = nlohmann::json::parse(ReadFileToString(dir_ / "demo" / "demo.json"));
  // --state-update both: the four variants with CUT3R's state update, then the four with TTT3R's.
  ASSERT_EQ(demo_json.at("variants").size(), 8u);
  for (int k = 0; k < 8; ++k) {
    const auto& v = demo_json["variants"][k];
    EXPECT_EQ(v.at("state_update"), k < 4 ? "cut3r" : "ttt3r") << v.dump();
    EXPECT_EQ(v.at("name").get<std::string>().find("_ttt3r") != std::string::npos, k >= 4) << v.dump();
    EXPECT_TRUE(v.at("ran").get<bool>()) << v.dump();
    EXPECT_EQ(v.at("frames").get<int>(), 10);
    EXPECT_TRUE(std::isfinite(v.at("ate_rmse").get<double>()) && v.at("ate_rmse").get<double>() > 0.0) << v.dump();
    EXPECT_DOUBLE_EQ(v.at("rpe_by_gap").at("1").at("trans_rmse").get<double>(), v.at("rpe_trans_rmse").get<double>());
    EXPECT_GT(v.at("rpe_by_gap").at("5").at("rot_deg_rmse").get<double>(), 0.0);
  }
  EXPECT_DOUBLE_EQ(demo_json["variants"][0]["ate_over_global_anchor"].get<double>(), 1.0);
  EXPECT_NE(demo_json["variants"][2]["ate_rmse"].get<double>(), demo_json["variants"][6]["ate_rmse"].get<double>())
      << "pgo and pgo_ttt3r gave the same trajectory";
  EXPECT_NE(demo.out.find("| pgo (Scal3R: online pose graph) |"), std::string::npos) << demo.out;
  EXPECT_EQ(CountLines(dir_ / "demo" / "chain" / "groundtruth.tum"), 10);
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_NE(missing.err.find("scal3r-synth.safetensors"), std::string::npos) << missing.err;
  EXPECT_NE(missing.err.find("nowhere"), std::string::npos) << missing.err;
  // Bad input is named.
  r = testing::RunScal3r({"train", "--stage", "backbone", "--model", "w4096-huge", "--data", data.string(), "--out",
                          (dir_ / "bad").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("w4096-huge"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "bad"));
  r = testing::RunScal3r({"train", "--model", "w128-d4-p8", "--data", data.string(), "--out", (dir_ / "bad").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--stage backbone"), std::string::npos) << r.err;
}

TEST_F(SynthCliTest, MissingEglIsNamedAndWritesNothing) {
  // GLVND finds no EGL vendor: what a machine without libegl-mesa0 sees.
  ::setenv("__EGL_VENDOR_LIBRARY_FILENAMES", (dir_ / "no_vendor.json").c_str(), 1);
  const auto out = dir_ / "no_egl";
  const auto r = testing::RunScal3r({"synth", "--frames", "2", "--size", "32x24", "--out", out.string()}, dir_);
  ::unsetenv("__EGL_VENDOR_LIBRARY_FILENAMES");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("EGL"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("libegl-mesa0"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
}

TEST_F(SynthCliTest, StreamedIntoRunAndScored) {
  const auto weights = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
  SCAL3R_SKIP_IF_MISSING(weights);
  const auto out = dir_ / "run";
  auto r = testing::RunScal3r({"run", "--input", "synth:indoor?seed=2&frames=8&size=64x48", "--weights", weights.string(),
                               "--size", "224", "--out", out.string(), "--threads", "2"}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("[scal3r run] 8/8"), std::string::npos) << r.err;  // progress: done/total, rate, ETA
  EXPECT_NE(r.err.find("frames/s  ETA"), std::string::npos) << r.err;
  EXPECT_EQ(CountLines(out / "trajectory.tum"), 8);
  EXPECT_EQ(CountLines(out / "groundtruth.tum"), 8);
  EXPECT_TRUE(std::filesystem::is_regular_file(out / "world.json"));
  r = testing::RunScal3r({"eval", "ate", "--gt", (out / "groundtruth.tum").string(), "--est",
                          (out / "trajectory.tum").string(), "--format", "tum", "--align", "sim3", "--json",
                          (dir_ / "ate.json").string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto ate = nlohmann::json::parse(ReadFileToString(dir_ / "ate.json"));
  EXPECT_EQ(ate.at("pairs").get<int>(), 8);  // every frame associated by timestamp
  EXPECT_TRUE(std::isfinite(ate.at("rmse").get<double>()));
  r = testing::RunScal3r({"run", "--input", "synth:indoor?sede=2", "--weights", weights.string(), "--out",
                          (dir_ / "bad").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("sede"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace scal3r
