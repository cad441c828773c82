// `scal3r run --export` / `--calib` / `--report`, `scal3r export` and `scal3r report` end to end on
// the tiny fixture model
// ($SCAL3R_CUT3R_FIXTURE, default ../shared/fixtures/cut3r_tiny), checked with Debian's colmap.
#include <algorithm>
#include <cmath>
#include <fstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/exe/test_frames.h"
#include "scal3r/io/colmap_model.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

cv::Mat Frame(int i, int w, int h) { return testing::TestFrame(i, w, h); }

class ExportCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::MakeTempDir("export_cli");
    weights_ = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  // Frames of 120 x 80 (the network sees 512 x 336 after the reference's resize and crop).
  std::filesystem::path Frames(const std::string& name, int n) { return testing::WriteTestFrames(dir_ / name, n, 120, 80); }
  std::filesystem::path dir_, weights_;
};

TEST_F(ExportCliTest, RunExportsAColmapModelColmapAcceptsAndNerfstudioTransforms) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed (scripts/install-deps.sh installs Debian's colmap)";
  const auto frames = Frames("frames", 8);
  const auto out = dir_ / "out";
  const testing::CliResult r = testing::RunScal3r(
      {"run", "--input", frames.string(), "--weights", weights_.string(), "--out", out.string(), "--reset-interval",
       "4", "--num-init-frames", "2", "--threads", "2", "--export", "colmap,nerfstudio"},
      dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // cameras.json: one entry per frame (overlap views removed), finite positive focals, the
  // network's intrinsics mapped to the 120 x 80 frame.
  const nlohmann::json cameras = nlohmann::json::parse(ReadFileToString(out / "cameras.json"));
  EXPECT_EQ(cameras["source"], "weiszfeld");
  ASSERT_EQ(cameras["frames"].size(), 8u);
  const int net_w = cameras["network"]["width"];
  for (const auto& f : cameras["frames"]) {
    EXPECT_EQ(f["width"], 120);
    const double fx = f["network"]["fx"], fx0 = f["original"]["fx"];
    EXPECT_TRUE(std::isfinite(fx) && fx > 0) << f.dump();
    EXPECT_EQ(f["network"]["cx"].get<double>(), net_w / 2);
    EXPECT_NEAR(fx0 / fx, 120.0 / 512.0, 1e-9);  // 120 x 80 -> 512 x 341 -> crop 512 x 336
  }
  // COLMAP: colmap reads it; images.txt's poses are trajectory.tum's.
  const auto sparse = out / "colmap" / "sparse" / "0";
  int rc = 0;
  const std::string analysis = testing::RunColmap("model_analyzer --path " + sparse.string(), &rc);
  ASSERT_EQ(rc, 0) << analysis;
  EXPECT_NE(analysis.find("Registered images: 8"), std::string::npos) << analysis;
  const Trajectory tum = ReadTumTrajectory(out / "trajectory.tum");
  const ColmapModel text = ReadColmapText(sparse);
  ASSERT_EQ(text.images.size(), 8u);
  for (const auto& [id, im] : text.images) {
    Eigen::Matrix4d cam_from_world = Eigen::Matrix4d::Identity();
    cam_from_world.topLeftCorner<3, 3>() =
        Eigen::Quaterniond(im.qvec[0], im.qvec[1], im.qvec[2], im.qvec[3]).toRotationMatrix();
    cam_from_world.topRightCorner<3, 1>() = im.tvec;
    EXPECT_LE((cam_from_world.inverse() - tum.world_from_cam[id - 1]).cwiseAbs().maxCoeff(), 1e-9) << im.name;
  }
  // Round trip through colmap: our text -> its binary equals our binary.
  std::filesystem::create_directories(dir_ / "converted");
  const std::string converted = testing::RunColmap("model_converter --input_path " + sparse.string() + " --output_path " +
                                           (dir_ / "converted").string() + " --output_type BIN",
                                       &rc);
  ASSERT_EQ(rc, 0) << converted;
  const ColmapModel ours = ReadColmapBinary(sparse), theirs = ReadColmapBinary(dir_ / "converted");
  EXPECT_EQ(theirs.cameras.at(1).params, ours.cameras.at(1).params);
  for (const auto& [id, im] : ours.images) EXPECT_EQ(theirs.images.at(id).tvec, im.tvec);
  ASSERT_EQ(theirs.points.size(), ours.points.size());
  for (const auto& [id, p] : ours.points) EXPECT_EQ(theirs.points.at(id).xyz, p.xyz);
  // nerfstudio: 8 frames whose images exist, the shared camera at the frame size.
  const nlohmann::json ns = nlohmann::json::parse(ReadFileToString(out / "nerfstudio" / "transforms.json"));
  EXPECT_EQ(ns["w"], 120);
  EXPECT_EQ(ns["h"], 80);
  ASSERT_EQ(ns["frames"].size(), 8u);
  for (const auto& f : ns["frames"]) {
    EXPECT_TRUE(std::filesystem::is_regular_file(out / "nerfstudio" / f["file_path"].get<std::string>()));
  }
}

// Tracks of a run of the embedded model (the tiny random weights put their points behind the
// cameras): the keyframe pixels the points came from, inside the 96 x 64 frames (COLMAP
// pixels), each 2-D point listed in its point's track; colmap counts the same and finds a small
// reprojection error.
TEST_F(ExportCliTest, AColmapExportOfTheEmbeddedModelHasTracksColmapCounts) {
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed (scripts/install-deps.sh installs Debian's colmap)";
  const auto out = dir_ / "embedded";
  const testing::CliResult r = testing::RunScal3r(
      {"run", "--input", "synth:indoor?seed=9&frames=8&size=96x64", "--out", out.string(), "--export", "colmap"}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto sparse = out / "colmap" / "sparse" / "0";
  int rc = 0;
  const std::string analysis = testing::RunColmap("model_analyzer --path " + sparse.string(), &rc);
  ASSERT_EQ(rc, 0) << analysis;
  const ColmapModel text = ReadColmapText(sparse);
  size_t observations = 0;
  for (const auto& [id, im] : text.images) {
    for (size_t k = 0; k < im.points2d.size(); ++k) {
      EXPECT_GE(im.points2d[k].x(), 0.0);
      EXPECT_LE(im.points2d[k].x(), 96.0);
      EXPECT_GE(im.points2d[k].y(), 0.0);
      EXPECT_LE(im.points2d[k].y(), 64.0);
      const auto& track = text.points.at(static_cast<uint64_t>(im.point3d_ids[k])).track;
      EXPECT_TRUE(std::any_of(track.begin(), track.end(),
                              [&](const ColmapTrackElement& e) { return e.image_id == id && e.point2d_idx == k; }));
    }
    observations += im.points2d.size();
  }
  EXPECT_GT(observations, 1000u);
  EXPECT_NE(analysis.find("Observations: " + std::to_string(observations)), std::string::npos) << analysis;
  const size_t at = analysis.find("Mean reprojection error: ");
  ASSERT_NE(at, std::string::npos) << analysis;
  const double error = std::stod(analysis.substr(at + 25));
  EXPECT_GT(error, 0.0);
  EXPECT_LT(error, 9.6) << "a tenth of the frame";
}

TEST_F(ExportCliTest, CalibrationReplacesTheEstimateAndExportReadsTheRunsInput) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const auto frames = Frames("frames", 6);
  const auto out = dir_ / "out";
  std::ofstream(dir_ / "calib.yaml") << "width: 120\nheight: 80\ncalibration: [100.0, 101.0, 59.5, 39.5]\n";
  testing::CliResult r = testing::RunScal3r({"run", "--input", frames.string(), "--weights", weights_.string(),
                                             "--out", out.string(), "--calib", (dir_ / "calib.yaml").string()},
                                            dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json cameras = nlohmann::json::parse(ReadFileToString(out / "cameras.json"));
  EXPECT_EQ(cameras["source"], "calibration");
  EXPECT_EQ(cameras["calibration"]["intrinsics"]["fy"], 101.0);
  int keyframes = 0;
  for (const auto& f : cameras["frames"]) keyframes += f["keyframe"].get<bool>() ? 1 : 0;
  ASSERT_GT(keyframes, 0);
  // No --images: the run's input folder from run.json.
  r = testing::RunScal3r({"export", "colmap", out.string(), "--frames", "keyframes", "--out", (dir_ / "c").string()},
                         dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find(std::to_string(keyframes) + " images"), std::string::npos) << r.out;
  const ColmapModel m = ReadColmapText(dir_ / "c" / "sparse" / "0");
  EXPECT_EQ(m.images.size(), static_cast<size_t>(keyframes));
  EXPECT_EQ(m.cameras.at(1).params, (std::vector<double>{100.0, 101.0, 60.0, 40.0}));
  // A synth: input has no folder: the run saves its frames for the exports.
  const auto synth_out = dir_ / "synth_out";
  r = testing::RunScal3r({"run", "--input", "synth:indoor?seed=9&frames=3&size=96x64", "--weights",
                          weights_.string(), "--out", synth_out.string(), "--export", "nerfstudio"},
                         dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json ns = nlohmann::json::parse(ReadFileToString(synth_out / "nerfstudio" / "transforms.json"));
  ASSERT_EQ(ns["frames"].size(), 3u);
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(synth_out / "frames"),
                          std::filesystem::directory_iterator{}),
            3);
  r = testing::RunScal3r({"export", "colmap", synth_out.string(), "--camera", "per-frame"}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReadColmapBinary(synth_out / "colmap" / "sparse" / "0").cameras.size(), 3u);
}

TEST_F(ExportCliTest, BadInputIsNamedWithExitCode2AndNothingIsLost) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const auto frames = Frames("frames", 4);
  const auto out = dir_ / "out";
  // A calibration for another frame size.
  std::ofstream(dir_ / "calib.yaml") << "width: 640\nheight: 480\ncalibration: [500, 500, 320, 240]\n";
  testing::CliResult r = testing::RunScal3r({"run", "--input", frames.string(), "--weights", weights_.string(),
                                             "--out", out.string(), "--calib", (dir_ / "calib.yaml").string()},
                                            dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("calib.yaml: calibration for 640x480, but 0000.png is 120x80"), std::string::npos) << r.err;
  std::ofstream(dir_ / "bad.yaml") << "width: 120\nheight: 80\ncalibration: [500, 500]\n";
  r = testing::RunScal3r({"run", "--input", frames.string(), "--weights", weights_.string(), "--out", out.string(),
                          "--calib", (dir_ / "bad.yaml").string()},
                         dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("bad.yaml: 'calibration' must hold 4 numbers"), std::string::npos) << r.err;
  // A folder that is no run.
  r = testing::RunScal3r({"export", "colmap", frames.string(), "--images", frames.string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("trajectory.tum: not found"), std::string::npos) << r.err;
  // A good run, then frames folders that do not match it.
  r = testing::RunScal3r({"run", "--input", frames.string(), "--weights", weights_.string(), "--out", out.string()},
                         dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto other = Frames("other", 3);
  r = testing::RunScal3r({"export", "colmap", out.string(), "--images", other.string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("0003.png: frame 3 of the run is missing"), std::string::npos) << r.err;
  cv::imwrite((other / "0003.png").string(), Frame(3, 60, 40));
  r = testing::RunScal3r({"export", "nerfstudio", out.string(), "--images", other.string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("0003.png: 60x40, but the run read it as 120x80"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / "nerfstudio"));
  EXPECT_FALSE(std::filesystem::exists(out / "nerfstudio.partial"));
  // An existing output folder is kept.
  std::filesystem::create_directories(dir_ / "mine");
  std::ofstream(dir_ / "mine" / "notes.txt") << "keep";
  r = testing::RunScal3r({"export", "colmap", out.string(), "--out", (dir_ / "mine").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("exists and is not empty"), std::string::npos) << r.err;
  EXPECT_EQ(ReadFileToString(dir_ / "mine" / "notes.txt"), "keep");
  r = testing::RunScal3r({"export", "colmap", out.string(), "--voxel", "-1"}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--voxel"), std::string::npos) << r.err;
  r = testing::RunScal3r({"export", "ply", out.string()}, dir_);
  EXPECT_EQ(r.exit_code, 2) << r.err;
}

TEST_F(ExportCliTest, ReportOfARunWithItsGroundTruthAndNamedErrors) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  // A synth: input writes its ground truth into the run folder; --report scores against it.
  const auto out = dir_ / "synth_out";
  testing::CliResult r = testing::RunScal3r({"run", "--input", "synth:indoor?seed=9&frames=6&size=96x64", "--weights",
                                             weights_.string(), "--out", out.string(), "--report"},
                                            dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string page = ReadFileToString(out / "report.html");
  EXPECT_NE(page.find("ATE RMSE (Sim(3), m)"), std::string::npos);
  EXPECT_NE(page.find("6 poses"), std::string::npos);
  EXPECT_TRUE(nlohmann::json::parse(ReadFileToString(out / "run.json"))["options"]["report"].get<bool>());
  // scal3r report on its own, to another file, with the ground truth given.
  r = testing::RunScal3r({"report", out.string(), "--gt", (out / "groundtruth.tum").string(), "--out",
                          (dir_ / "page.html").string(), "--max-points", "10"},
                         dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("of "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ATE"), std::string::npos) << r.out;
  EXPECT_TRUE(std::filesystem::is_regular_file(dir_ / "page.html"));
  // Bad input: exit 2 with the file named, nothing written.
  r = testing::RunScal3r({"report", dir_.string(), "--out", (dir_ / "none.html").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("run.json: not found"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "none.html"));
  r = testing::RunScal3r({"report", out.string(), "--gt", (dir_ / "missing.tum").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("missing.tum"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace scal3r
