// `scal3r run` on a live input: an HTTP MJPEG stream served on 127.0.0.1 by the test (as an IP
// camera serves it; OpenCV's FFmpeg backend reads it). A finite stream with --drop-frames never
// reconstructs what the same JPEG files give as a folder; an endless stream faster than the model
// drops frames (counted in run.json) and SIGTERM ends the run with every output written; a stream
// that cannot be opened is bad input. The committed demonstration model on rendered frames.
#include <signal.h>

#include <chrono>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"
// After Eigen: httplib pulls in system headers whose macros break Eigen's templates.
#include "scal3r/io/mjpeg_stream_testing.h"

namespace scal3r {
namespace {

namespace fs = std::filesystem;
using testing::MjpegTestServer;
const fs::path kModel = fs::path(SCAL3R_SOURCE_DIR) / "models" / "scal3r-synth.safetensors";

// A rendered indoor sequence (scal3r synth), its frames in order, BGR.
std::vector<cv::Mat> RenderFrames(const fs::path& dir, int n) {
  const testing::CliResult r = testing::RunScal3r({"synth", "--world", "indoor", "--seed", "1001", "--frames",
                                                   std::to_string(n), "--size", "128x96", "--fps", "10", "--out",
                                                   (dir / "seq").string()}, dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir / "seq" / "rgb")) files.push_back(e.path());
  // TUM names: the timestamp (numeric order).
  std::sort(files.begin(), files.end(),
            [](const fs::path& a, const fs::path& b) { return std::stod(a.stem().string()) < std::stod(b.stem().string()); });
  std::vector<cv::Mat> frames;
  for (const fs::path& f : files) frames.push_back(cv::imread(f.string()));
  EXPECT_EQ(static_cast<int>(frames.size()), n);
  return frames;
}

nlohmann::json ReadRunJson(const fs::path& out) { return nlohmann::json::parse(ReadFileToString(out / "run.json")); }

int Rows(const fs::path& file) {
  std::ifstream in(file);
  int n = 0;
  for (std::string line; std::getline(in, line);) ++n;
  return n;
}

class RunLive : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " is not committed (models/README.md)";
    dir_ = testing::MakeTempDir("run_live");
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  fs::path dir_;
};

TEST_F(RunLive, FiniteStreamWithoutDropsReconstructsLikeItsFrames) {
  constexpr int kFrames = 24;
  const std::vector<cv::Mat> frames = RenderFrames(dir_, kFrames);
  ASSERT_EQ(static_cast<int>(frames.size()), kFrames);
  // The folder: the very JPEG files the stream sends.
  fs::create_directories(dir_ / "jpeg");
  for (int i = 0; i < kFrames; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "frame_%04d.jpg", i);
    cv::imwrite((dir_ / "jpeg" / name).string(), frames[static_cast<size_t>(i)], {cv::IMWRITE_JPEG_QUALITY, 95});
  }
  const std::vector<std::string> common = {"--threads", "1", "--sync-global-solves", "--no-loop-closure"};
  auto folder_args = std::vector<std::string>{"run", "--input", (dir_ / "jpeg").string(), "--out", (dir_ / "folder").string()};
  folder_args.insert(folder_args.end(), common.begin(), common.end());
  const testing::CliResult folder = testing::RunScal3r(folder_args, dir_);
  ASSERT_EQ(folder.exit_code, 0) << folder.err;

  MjpegTestServer server(frames, 30.0, MjpegTestServer::Mode::kEnd);
  const double before = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  auto live_args = std::vector<std::string>{"run", "--input", server.url(), "--drop-frames", "never", "--out",
                                            (dir_ / "live").string(), "--export", "colmap"};
  live_args.insert(live_args.end(), common.begin(), common.end());
  const testing::CliResult live = testing::RunScal3r(live_args, dir_);
  ASSERT_EQ(live.exit_code, 0) << live.err;
  EXPECT_EQ(server.served(), kFrames);

  const Trajectory a = ReadTumTrajectory(dir_ / "folder" / "trajectory.tum");
  const Trajectory b = ReadTumTrajectory(dir_ / "live" / "trajectory.tum");
  ASSERT_EQ(a.size(), static_cast<size_t>(kFrames));
  ASSERT_EQ(b.size(), static_cast<size_t>(kFrames));
  // Capture times in Unix seconds, increasing.
  for (size_t i = 0; i < b.size(); ++i) {
    EXPECT_GE(b.timestamps_s[i], before) << i;
    if (i > 0) {
      EXPECT_GT(b.timestamps_s[i], b.timestamps_s[i - 1]) << i;
    }
  }
  // FFmpeg's JPEG decoder is not libjpeg's: the pixels differ by a level here and there, the
  // poses by a little (both start at the identity).
  double length = 0, max_diff = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    if (i > 0) length += (a.world_from_cam[i].topRightCorner<3, 1>() - a.world_from_cam[i - 1].topRightCorner<3, 1>()).norm();
    max_diff = std::max(max_diff, (a.world_from_cam[i].topRightCorner<3, 1>() - b.world_from_cam[i].topRightCorner<3, 1>()).norm());
  }
  std::printf("path length %.4f, max position difference live vs folder %.5f\n", length, max_diff);
  EXPECT_GT(length, 0.0);
  EXPECT_LT(max_diff, 0.01 * length);  // 0.0019 of 2.71 measured

  const nlohmann::json run = ReadRunJson(dir_ / "live");
  EXPECT_TRUE(run["summary"]["live_input"].get<bool>());
  EXPECT_EQ(run["summary"]["captured_frames"].get<int>(), kFrames);
  EXPECT_EQ(run["summary"]["dropped_frames"].get<int>(), 0);
  EXPECT_FALSE(run["summary"]["interrupted"].get<bool>());
  EXPECT_EQ(run["options"]["drop_frames"].get<std::string>(), "never");
  // The export reads the frames the run saved (a live input has no folder of its own).
  EXPECT_TRUE(fs::is_regular_file(dir_ / "live" / "frames" / "frame_0.png"));
  EXPECT_TRUE(fs::is_regular_file(dir_ / "live" / "colmap" / "sparse" / "0" / "images.txt") ||
              fs::is_regular_file(dir_ / "live" / "colmap" / "sparse" / "0" / "images.bin"));
}

TEST_F(RunLive, EndlessStreamDropsFramesAndStopsOnSigterm) {
  const std::vector<cv::Mat> frames = RenderFrames(dir_, 20);
  ASSERT_EQ(frames.size(), 20u);
  // 100 frames per second: faster than the model on this machine, so the queue drops.
  MjpegTestServer server(frames, 100.0, MjpegTestServer::Mode::kLoop);
  const fs::path out = dir_ / "live";
  const pid_t pid = testing::SpawnScal3r({"run", "--input", server.url(), "--out", out.string(), "--threads", "1"},
                                         {}, dir_, "live");
  const auto start = std::chrono::steady_clock::now();
  while (Rows(out / "trajectory.tum") < 8 && std::chrono::steady_clock::now() - start < std::chrono::seconds(120)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(Rows(out / "trajectory.tum"), 8) << ReadFileToString(dir_ / "live.err");
  ::kill(pid, SIGTERM);
  ASSERT_EQ(testing::WaitForExit(pid, 120.0), 0) << ReadFileToString(dir_ / "live.err");
  const nlohmann::json run = ReadRunJson(out);
  const nlohmann::json& s = run["summary"];
  EXPECT_TRUE(s["interrupted"].get<bool>());
  EXPECT_TRUE(s["live_input"].get<bool>());
  const int64_t done = s["frames"].get<int64_t>(), captured = s["captured_frames"].get<int64_t>(),
                dropped = s["dropped_frames"].get<int64_t>();
  EXPECT_GE(done, 8);
  EXPECT_GT(dropped, 0);
  // Captured = processed + dropped + what was still queued (2) or being decoded (1) at the stop.
  EXPECT_GE(captured, done + dropped);
  EXPECT_LE(captured, done + dropped + 3);
  EXPECT_EQ(run["options"]["drop_frames"].get<std::string>(), "oldest");
  const Trajectory t = ReadTumTrajectory(out / "trajectory.tum");
  EXPECT_EQ(static_cast<int64_t>(t.size()), done);
  // The frames' positions in the stream skip the dropped ones.
  const nlohmann::json& per_frame = run["frames"];
  ASSERT_EQ(static_cast<int64_t>(per_frame.size()), done);
  EXPECT_GT(per_frame.back()["frame"].get<int64_t>(), done - 1);
  EXPECT_NE(ReadFileToString(dir_ / "live.out").find("captured frames dropped"), std::string::npos);
  // Progress without a total: frames done and the rate.
  const std::string err = ReadFileToString(dir_ / "live.err");
  EXPECT_NE(err.find("[scal3r run] 5 frames"), std::string::npos) << err;
  EXPECT_EQ(err.find("/0 "), std::string::npos) << err;
  for (const char* f : {"points.ply", "cameras.json", "keyframes.txt"}) EXPECT_TRUE(fs::is_regular_file(out / f)) << f;
}

// A live run stopped with SIGTERM keeps its checkpoint (--checkpoint-every) and goes on with
// --resume on the frames that come now: one trajectory, frame indices and capture times counting on
// across the stop, the counts of both processes in run.json.
TEST_F(RunLive, StoppedLiveRunResumesWithTheFramesThatComeNow) {
  const std::vector<cv::Mat> frames = RenderFrames(dir_, 20);
  ASSERT_EQ(frames.size(), 20u);
  MjpegTestServer server(frames, 30.0, MjpegTestServer::Mode::kLoop);
  const fs::path out = dir_ / "live";
  std::vector<std::string> args = {"run", "--input", server.url(), "--out", out.string(), "--threads", "1",
                                   "--checkpoint-every", "1000", "--no-loop-closure"};
  const auto run_until = [&](const std::vector<std::string>& a, int rows, const std::string& tag) {
    const pid_t pid = testing::SpawnScal3r(a, {}, dir_, tag);
    const auto start = std::chrono::steady_clock::now();
    while (Rows(out / "trajectory.tum") < rows && std::chrono::steady_clock::now() - start < std::chrono::seconds(120)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ::kill(pid, SIGTERM);
    EXPECT_EQ(testing::WaitForExit(pid, 120.0), 0) << ReadFileToString(dir_ / (tag + ".err"));
  };
  run_until(args, 6, "first");
  ASSERT_TRUE(fs::exists(out / "checkpoint.bin")) << ReadFileToString(dir_ / "first.err");
  const nlohmann::json first = ReadRunJson(out);
  const int64_t first_frames = first["summary"]["frames"].get<int64_t>();
  const int64_t first_captured = first["summary"]["captured_frames"].get<int64_t>();
  const double first_end = ReadTumTrajectory(out / "trajectory.tum").timestamps_s.back();
  args.push_back("--resume");
  run_until(args, static_cast<int>(first_frames) + 6, "second");
  ASSERT_TRUE(fs::exists(out / "checkpoint.bin"));
  const nlohmann::json run = ReadRunJson(out);
  const nlohmann::json& s = run["summary"];
  EXPECT_EQ(s["resumes"].get<int>(), 1);
  EXPECT_GE(s["frames"].get<int64_t>(), first_frames + 6);
  EXPECT_GT(s["captured_frames"].get<int64_t>(), first_captured);
  const Trajectory t = ReadTumTrajectory(out / "trajectory.tum");
  ASSERT_EQ(static_cast<int64_t>(t.size()), s["frames"].get<int64_t>());
  EXPECT_GT(t.timestamps_s[static_cast<size_t>(first_frames)], first_end);
  for (size_t i = 1; i < t.size(); ++i) EXPECT_GT(t.timestamps_s[i], t.timestamps_s[i - 1]) << i;
  const nlohmann::json& per_frame = run["frames"];
  ASSERT_EQ(per_frame.size(), t.size());
  for (size_t i = 1; i < per_frame.size(); ++i) {
    EXPECT_GT(per_frame[i]["frame"].get<int64_t>(), per_frame[i - 1]["frame"].get<int64_t>()) << i;
  }
  // Positions in the stream: every captured frame counts once (the dropped ones leave gaps).
  EXPECT_LT(per_frame.back()["frame"].get<int64_t>(), s["captured_frames"].get<int64_t>());
}

TEST_F(RunLive, StreamThatCannotBeOpenedIsBadInput) {
  const std::string url = "http://127.0.0.1:" + std::to_string(testing::FreeLoopbackPort()) + "/stream.mjpg";
  const testing::CliResult r = testing::RunScal3r({"run", "--input", url, "--out", (dir_ / "out").string(),
                                                   "--stream-timeout", "3"}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find(url + ": cannot open the stream"), std::string::npos) << r.err;
  const testing::CliResult c = testing::RunScal3r({"run", "--input", "cam:97", "--out", (dir_ / "out").string()}, dir_);
  EXPECT_EQ(c.exit_code, 2);
  EXPECT_NE(c.err.find("cam:97: no such camera"), std::string::npos) << c.err;
  const testing::CliResult p = testing::RunScal3r({"run", "--input", url, "--drop-frames", "sometimes"}, dir_);
  EXPECT_EQ(p.exit_code, 2);
  EXPECT_NE(p.err.find("--drop-frames"), std::string::npos) << p.err;
}

}  // namespace
}  // namespace scal3r
