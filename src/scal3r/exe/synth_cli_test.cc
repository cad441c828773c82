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
