// `scal3r run` end to end on the tiny fixture model ($SCAL3R_CUT3R_FIXTURE, default
// ../shared/fixtures/cut3r_tiny) with generated frames: an image folder with resets, a video,
// and bad input.
#include <cmath>
#include <cstring>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/exe/test_frames.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

cv::Mat Frame(int i, int w = 96, int h = 64) { return testing::TestFrame(i, w, h); }

class RunCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::MakeTempDir("run_cli");
    weights_ = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path Frames(const std::string& name, int n) { return testing::WriteTestFrames(dir_ / name, n); }
  std::filesystem::path dir_, weights_;
};

TEST_F(RunCliTest, ImageFolderWithResets) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const auto frames = Frames("frames", 8);
  const auto out = dir_ / "out";
  const testing::CliResult r = testing::RunScal3r(
      {"run", "--input", frames.string(), "--weights", weights_.string(), "--out", out.string(), "--reset-interval", "4",
       "--num-init-frames", "2", "--threads", "2"},
      dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // The trajectory: one pose per input frame (overlap views removed), read back by scal3r eval.
  const testing::CliResult eval = testing::RunScal3r(
      {"eval", "ate", "--gt", (out / "trajectory.tum").string(), "--est", (out / "trajectory.tum").string(),
       "--format", "tum", "--json", (dir_ / "ate.json").string()},
      dir_);
  ASSERT_EQ(eval.exit_code, 0) << eval.err;
  EXPECT_EQ(nlohmann::json::parse(ReadFileToString(dir_ / "ate.json"))["pairs"].get<int>(), 8);
  // run.json: summary and per-view timings.
  const nlohmann::json report = nlohmann::json::parse(ReadFileToString(out / "run.json"));
  EXPECT_EQ(report["summary"]["frames"].get<int>(), 8);
  EXPECT_EQ(report["summary"]["views"].get<int>(), 10);  // two overlap views after resets
  EXPECT_TRUE(report["options"]["background_global_solves"].get<bool>());  // the default
  EXPECT_EQ(report["frames"].size(), 10u);
  for (const char* key : {"forward_s", "keyframe_s", "pgo_s", "loop_s"}) EXPECT_TRUE(report["frames"][0].contains(key)) << key;
  EXPECT_GT(report["summary"]["fps"].get<double>(), 0.0);
  // The point cloud: binary little-endian PLY, x y z float + uchar rgb + where each point was
  // seen (int row of the 8 frames, float u v inside the 120 x 80 frame), size consistent.
  const std::string ply = ReadFileToString(out / "points.ply");
  ASSERT_EQ(ply.rfind("ply\nformat binary_little_endian 1.0\n", 0), 0u);
  EXPECT_NE(ply.find("property uchar blue\nproperty int frame\nproperty float u\nproperty float v\nend_header\n"),
            std::string::npos);
  const size_t header_end = ply.find("end_header\n") + 11;
  const size_t count_at = ply.find("element vertex ") + 15;
  const long count = std::stol(ply.substr(count_at));
  EXPECT_GT(count, 0);
  ASSERT_EQ(ply.size() - header_end, static_cast<size_t>(count) * 27);
  for (long i = 0; i < count; ++i) {
    int32_t row = 0;
    float u = 0, v = 0;
    std::memcpy(&row, ply.data() + header_end + 27 * i + 15, 4);
    std::memcpy(&u, ply.data() + header_end + 27 * i + 19, 4);
    std::memcpy(&v, ply.data() + header_end + 27 * i + 23, 4);
    ASSERT_TRUE(row >= 0 && row < 8 && u >= -0.5f && u <= 119.5f && v >= -0.5f && v <= 79.5f)
        << "vertex " << i << ": row " << row << " at " << u << ", " << v;
  }
  EXPECT_FALSE(ReadFileToString(out / "keyframes.txt").empty());
}

TEST_F(RunCliTest, Video) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const auto video = dir_ / "clip.avi";
  {
    cv::VideoWriter writer(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10, cv::Size(96, 64));
    ASSERT_TRUE(writer.isOpened());
    for (int i = 0; i < 6; ++i) writer.write(Frame(i));
  }
  const auto out = dir_ / "video_out";
  const testing::CliResult r = testing::RunScal3r(
      {"run", "--input", video.string(), "--weights", weights_.string(), "--out", out.string(), "--frame-interval", "2",
       "--save-maps", "--export", "colmap"},
      dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json report = nlohmann::json::parse(ReadFileToString(out / "run.json"));
  EXPECT_EQ(report["summary"]["frames"].get<int>(), 3);
  // --export on a video: its frames are saved (as PNG) for the COLMAP model's images.
  for (const char* name : {"frame_0.png", "frame_2.png", "frame_4.png"}) {
    EXPECT_TRUE(std::filesystem::is_regular_file(out / "frames" / name)) << name;
    EXPECT_TRUE(std::filesystem::is_regular_file(out / "colmap" / "images" / name)) << name;
  }
  EXPECT_NE(ReadFileToString(out / "colmap" / "sparse" / "0" / "images.txt").find(" frame_2.png\n"), std::string::npos);
  // Per-frame maps: frames 0, 2, 4 of the video, H x W float32 .npy.
  for (const char* name : {"frame_0", "frame_2", "frame_4"}) {
    for (const char* kind : {"_depth.npy", "_conf.npy"}) {
      const std::string bytes = ReadFileToString(out / "maps" / (std::string(name) + kind));
      EXPECT_EQ(bytes.compare(0, 6, "\x93NUMPY"), 0) << name << kind;
      EXPECT_NE(bytes.find("'shape': (" + std::to_string(report["summary"]["frame_hw"][0].get<int>()) + ", "),
                std::string::npos);
    }
  }
}

TEST_F(RunCliTest, ExportFramesFeedsRun) {
  const auto sequence = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "sequence.pth";
  SCAL3R_SKIP_IF_MISSING(sequence);
  const auto frames = dir_ / "exported";
  testing::CliResult r = testing::RunScal3r({"export-frames", "--input", sequence.string(), "--out", frames.string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  int count = 0;
  for (const auto& entry : std::filesystem::directory_iterator(frames)) {
    const cv::Mat m = cv::imread(entry.path().string());
    EXPECT_EQ(m.cols, 96);
    EXPECT_EQ(m.rows, 64);
    ++count;
  }
  EXPECT_EQ(count, 9);
  EXPECT_EQ(testing::RunScal3r({"export-frames", "--input", sequence.string(), "--key", "nope", "--out", frames.string()}, dir_)
                .exit_code,
            2);
}

TEST_F(RunCliTest, TumStyleNamesGiveTimestamps) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const auto folder = dir_ / "tum_names";
  std::filesystem::create_directories(folder);
  const char* names[] = {"1311868164.363181", "1311868164.399026", "1311868164.430940"};
  for (int i = 0; i < 3; ++i) cv::imwrite((folder / (std::string(names[i]) + ".png")).string(), Frame(i));
  const auto out = dir_ / "tum_out";
  const testing::CliResult r = testing::RunScal3r(
      {"run", "--input", folder.string(), "--weights", weights_.string(), "--out", out.string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream in(out / "trajectory.tum");
  for (const char* name : names) {
    double t = 0.0;
    std::string rest;
    in >> t;
    std::getline(in, rest);
    EXPECT_EQ(t, std::stod(name));
  }
}

TEST_F(RunCliTest, PresetsAndOverrides) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const auto frames = Frames("preset", 3);
  const auto out = dir_ / "preset_out";
  const testing::CliResult r = testing::RunScal3r(
      {"run", "--input", frames.string(), "--weights", weights_.string(), "--out", out.string(), "--preset", "kitti",
       "--kf-window", "3", "--skip-pgo", "--sync-global-solves", "--reject-above", "1.345"},
      dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json options = nlohmann::json::parse(ReadFileToString(out / "run.json"))["options"];
  EXPECT_EQ(options["kf_window"].get<int>(), 3);         // the flag wins
  EXPECT_EQ(options["nkf_buffer_size"].get<int>(), 8);   // from the preset
  EXPECT_EQ(options["max_ref_frames"].get<int>(), 12);
  EXPECT_EQ(options["reset_interval"].get<int>(), 10);
  EXPECT_EQ(options["num_init_frames"].get<int>(), 2);
  EXPECT_FALSE(options["pgo"].get<bool>());
  EXPECT_FALSE(options["background_global_solves"].get<bool>());  // --sync-global-solves
  EXPECT_DOUBLE_EQ(options["finalize_reject_above"].get<double>(), 1.345);
  // With the pose graph on (random test weights: nothing fits), a low threshold leaves factors out.
  for (const char* threshold : {"0", "0.05"}) {
    const auto rejected_out = dir_ / (std::string("rejected_") + threshold);
    const testing::CliResult rr = testing::RunScal3r(
        {"run", "--input", frames.string(), "--weights", weights_.string(), "--out", rejected_out.string(),
         "--sync-global-solves", "--reject-above", threshold},
        dir_);
    ASSERT_EQ(rr.exit_code, 0) << rr.err;
    const nlohmann::json summary = nlohmann::json::parse(ReadFileToString(rejected_out / "run.json"))["summary"];
    if (std::string(threshold) == "0") {
      EXPECT_EQ(summary["finalize_rejected_factors"].get<int>(), 0) << summary.dump();
    } else {
      EXPECT_GT(summary["finalize_rejected_factors"].get<int>(), 0) << summary.dump();
    }
  }
  const testing::CliResult negative = testing::RunScal3r(
      {"run", "--input", frames.string(), "--weights", weights_.string(), "--reject-above", "-1"}, dir_);
  EXPECT_EQ(negative.exit_code, 2);
  EXPECT_NE(negative.err.find("reject-above"), std::string::npos) << negative.err;
  EXPECT_EQ(testing::RunScal3r({"run", "--input", frames.string(), "--weights", weights_.string(), "--preset", "nope"}, dir_)
                .exit_code,
            2);
}

TEST_F(RunCliTest, BadInputIsNamed) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const auto frames = Frames("ok", 2);
  testing::CliResult r = testing::RunScal3r(
      {"run", "--input", frames.string(), "--weights", (dir_ / "missing.pth").string(), "--out", (dir_ / "o").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("missing.pth"), std::string::npos) << r.err;
  std::filesystem::create_directories(dir_ / "empty");
  r = testing::RunScal3r({"run", "--input", (dir_ / "empty").string(), "--weights", weights_.string(), "--out",
                          (dir_ / "o").string()},
                         dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("no images"), std::string::npos) << r.err;
  // A frame of another size stops the run with its name; the partial trajectory stays readable.
  const auto mixed = Frames("mixed", 3);
  cv::imwrite((mixed / "0003.png").string(), Frame(3, 64, 96));
  const auto out = dir_ / "mixed_out";
  r = testing::RunScal3r({"run", "--input", mixed.string(), "--weights", weights_.string(), "--out", out.string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("0003.png"), std::string::npos) << r.err;
  const testing::CliResult eval = testing::RunScal3r(
      {"eval", "ate", "--gt", (out / "trajectory.tum").string(), "--est", (out / "trajectory.tum").string(), "--format", "tum"},
      dir_);
  EXPECT_EQ(eval.exit_code, 0) << eval.err;
}

}  // namespace
}  // namespace scal3r
