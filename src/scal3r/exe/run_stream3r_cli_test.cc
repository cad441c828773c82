// `scal3r run` with the STream3R backbone end to end on the tiny fixture model
// ($SCAL3R_STREAM3R_FIXTURE, default ../shared/fixtures/stream3r_tiny; its config.json is found
// next to the weights) with generated frames: detection from the checkpoint, resets with overlap
// views, the per-dataset presets, and bad input.
#include <cmath>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/exe/test_frames.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

cv::Mat Frame(int i, int w = 96, int h = 64) { return testing::TestFrame(i, w, h); }

class RunStream3rCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::MakeTempDir("run_stream3r_cli");
    weights_ = testing::DataDir("SCAL3R_STREAM3R_FIXTURE", "fixtures/stream3r_tiny") / "model.pth";
    SCAL3R_SKIP_IF_MISSING(weights_);
    frames_ = testing::WriteTestFrames(dir_ / "frames", 7);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::vector<std::string> Args(const std::string& out) const {
    return {"run", "--input", frames_.string(), "--weights", weights_.string(), "--out", (dir_ / out).string(),
            "--size", "126", "--threads", "2"};
  }
  std::filesystem::path dir_, weights_, frames_;
};

TEST_F(RunStream3rCliTest, DetectsBackboneAndRunsWithResets) {
  auto args = Args("out");
  for (const char* a : {"--reset-interval", "3", "--save-maps"}) args.push_back(a);
  const testing::CliResult r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json report = nlohmann::json::parse(ReadFileToString(dir_ / "out" / "run.json"));
  EXPECT_EQ(report["options"]["backbone"], "stream3r");
  EXPECT_EQ(report["options"]["size"], 126);
  EXPECT_EQ(report["summary"]["frames"].get<int>(), 7);
  EXPECT_EQ(report["summary"]["views"].get<int>(), 9);  // overlap views after frames 3 and 6
  EXPECT_EQ(report["summary"]["frame_hw"], nlohmann::json::array({84, 126}));
  // One finite pose per input frame, the first at the origin.
  std::ifstream in(dir_ / "out" / "trajectory.tum");
  std::string line;
  int lines = 0;
  while (std::getline(in, line)) {
    double v[8];
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf %lf %lf %lf %lf %lf %lf %lf", v, v + 1, v + 2, v + 3, v + 4, v + 5, v + 6, v + 7), 8) << line;
    for (double x : v) EXPECT_TRUE(std::isfinite(x)) << line;
    if (lines == 0) EXPECT_NEAR(std::abs(v[7]), 1.0, 1e-6) << line;
    ++lines;
  }
  EXPECT_EQ(lines, 7);
  EXPECT_TRUE(std::filesystem::exists(dir_ / "out" / "maps" / "0000_depth.npy"));
  EXPECT_GT(std::filesystem::file_size(dir_ / "out" / "points.ply"), 200u);
  // cameras.json: STream3R's predicted intrinsics (principal point at (W / 2, H / 2) of the
  // 126 x 84 input by its pose encoding), one entry per frame.
  const nlohmann::json cameras = nlohmann::json::parse(ReadFileToString(dir_ / "out" / "cameras.json"));
  EXPECT_EQ(cameras["source"], "stream3r");
  ASSERT_EQ(cameras["frames"].size(), 7u);
  for (const auto& f : cameras["frames"]) {
    EXPECT_NEAR(f["network"]["cx"].get<double>(), 63.0, 1e-4) << f.dump();
    EXPECT_NEAR(f["network"]["cy"].get<double>(), 42.0, 1e-4) << f.dump();
    const double fx = f["network"]["fx"];
    EXPECT_TRUE(std::isfinite(fx) && fx > 0) << f.dump();
  }
}

TEST_F(RunStream3rCliTest, PresetsSetTheReferenceSettings) {
  auto args = Args("tum");
  for (const char* a : {"--preset", "tum"}) args.push_back(a);
  testing::CliResult r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  nlohmann::json o = nlohmann::json::parse(ReadFileToString(dir_ / "tum" / "run.json"))["options"];
  EXPECT_EQ(o["kf_gate"], "on");  // keyframe-only cache
  EXPECT_EQ(o["kf_window"], 12);
  EXPECT_EQ(o["max_ref_frames"], 12);
  EXPECT_EQ(o["num_init_frames"], 1);
  EXPECT_EQ(o["cache_window"], 0);

  args = Args("vkitti");
  for (const char* a : {"--preset", "vkitti", "--kf-window", "3"}) args.push_back(a);
  r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  o = nlohmann::json::parse(ReadFileToString(dir_ / "vkitti" / "run.json"))["options"];
  EXPECT_EQ(o["cache_window"], 8);
  EXPECT_EQ(o["reset_interval"], 20);
  EXPECT_EQ(o["kf_window"], 3);  // an explicit flag wins over the preset
}

TEST_F(RunStream3rCliTest, BadInputIsANamedError) {
  // CUT3R weights forced through the STream3R loader.
  auto args = Args("bad1");
  args[4] = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny").string() + "/model.pth";
  args.push_back("--backbone");
  args.push_back("stream3r");
  testing::CliResult r = testing::RunScal3r(args, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("not a STream3R checkpoint"), std::string::npos) << r.err;
  // A broken config file.
  const auto config = dir_ / "config.json";
  WriteFileAtomically(config, "{\"model\": {\"dino_heads\": \"four\"}}");
  args = Args("bad2");
  args.push_back("--model-config");
  args.push_back(config.string());
  r = testing::RunScal3r(args, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("dino_heads"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(config.string()), std::string::npos) << r.err;
  // A size that is no multiple of the patch size.
  args = Args("bad3");
  args[8] = "130";
  r = testing::RunScal3r(args, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("multiple of 14"), std::string::npos) << r.err;
  // TTT3R's state update needs a recurrent state: refused before anything is written.
  args = Args("bad4");
  args.push_back("--state-update");
  args.push_back("ttt3r");
  r = testing::RunScal3r(args, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("CUT3R backbone only"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "bad4" / "trajectory.tum"));
}

}  // namespace
}  // namespace scal3r
