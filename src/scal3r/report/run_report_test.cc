#include "scal3r/report/run_report.h"

#include <random>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/io/ply_writer.h"
#include "scal3r/io/run_cameras.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

// A run folder of 40 frames on a circle looking inwards at a coloured sphere of 3,000 points,
// every 5th frame a keyframe, one loop (view 39 -> view 2), and a ground truth that is the
// trajectory under a similarity (so its Sim(3) ATE is 0).
std::filesystem::path MakeRun(const std::string& name, Trajectory* gt_out = nullptr) {
  const auto dir = testing::MakeTempDir(name);
  Trajectory t, gt;
  nlohmann::json frames = nlohmann::json::array();
  RunCameras cameras;
  cameras.source = "weiszfeld";
  cameras.network_width = 128;
  cameras.network_height = 96;
  const Eigen::Matrix3d R_gt = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  for (int i = 0; i < 40; ++i) {
    const double a = 2 * M_PI * i / 40;
    const Eigen::Vector3d c(4 * std::sin(a), 0.3 * std::sin(3 * a), -4 * std::cos(a));
    const Eigen::Vector3d z = (-c).normalized(), y(0, 1, 0), x = y.cross(z).normalized();
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.block<3, 1>(0, 0) = x;
    T.block<3, 1>(0, 1) = z.cross(x);
    T.block<3, 1>(0, 2) = z;
    T.topRightCorner<3, 1>() = c;
    t.timestamps_s.push_back(i * 0.1);
    t.world_from_cam.push_back(T);
    Eigen::Matrix4d G = Eigen::Matrix4d::Identity();
    G.topLeftCorner<3, 3>() = R_gt * T.topLeftCorner<3, 3>();
    G.topRightCorner<3, 1>() = 2.5 * R_gt * c + Eigen::Vector3d(1, -2, 3);
    gt.timestamps_s.push_back(i * 0.1);
    gt.world_from_cam.push_back(G);
    nlohmann::json loops = nlohmann::json::array();
    if (i == 39) loops.push_back({39, 2});
    frames.push_back({{"view", i}, {"frame", i}, {"forward_s", 0.05 + 0.001 * i}, {"keyframe_s", 0.002},
                      {"pgo_s", 0.004}, {"loop_s", 0.001}, {"keyframe", i % 5 == 0}, {"loops", loops},
                      {"rss_mib", 300.0 + i}});
    RunFrameCamera f;
    f.index = i;
    f.name = std::to_string(i) + ".png";
    f.timestamp = i * 0.1;
    f.keyframe = i % 5 == 0;
    f.width = 128;
    f.height = 96;
    f.network = f.original = {90, 90, 64, 48};
    cameras.frames.push_back(f);
  }
  ComputeMedianIntrinsics(&cameras);
  WriteRunCameras(dir / "cameras.json", cameras);
  WriteTumTrajectory(dir / "trajectory.tum", t);
  WriteTumTrajectory(dir / "groundtruth.tum", gt);
  nlohmann::json run;
  run["options"] = {{"input", "frames"}, {"backbone", "cut3r"}};
  run["summary"] = {{"frames", 40}, {"keyframes", 8}, {"loops", 1}, {"fps", 12.5}};
  run["frames"] = frames;
  WriteFileAtomically(dir / "run.json", run.dump(1));
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n(0, 1);
  std::vector<ColoredPoint> cloud;
  for (int i = 0; i < 3000; ++i) {
    ColoredPoint p;
    p.position = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized().cast<float>();
    p.r = static_cast<uint8_t>(127 + 127 * p.position.x());
    p.g = static_cast<uint8_t>(127 + 127 * p.position.y());
    p.b = 230;
    cloud.push_back(p);
  }
  WritePly(dir / "points.ply", cloud);
  if (gt_out != nullptr) *gt_out = gt;
  return dir;
}

size_t Count(const std::string& text, const std::string& what) {
  size_t n = 0;
  for (size_t pos = text.find(what); pos != std::string::npos; pos = text.find(what, pos + 1)) ++n;
  return n;
}

TEST(RunReport, PlotsTablesAndTheViewerDataAreInOneFile) {
  const auto dir = MakeRun("report_page");
  ReportOptions o;
  o.run_dir = dir;
  o.ground_truth = dir / "groundtruth.tum";
  o.max_viewer_points = 1000;
  const ReportSummary s = WriteRunReport(o);
  EXPECT_EQ(s.path, dir / "report.html");
  ASSERT_TRUE(s.ate_rmse.has_value());
  EXPECT_LT(*s.ate_rmse, 1e-6);  // the ground truth is a similarity of the trajectory
  EXPECT_EQ(s.points, 3000);
  EXPECT_EQ(s.viewer_points, 1000);
  const std::string page = ReadFileToString(s.path);
  // Top and side views, ATE, latency, memory: five SVG plots.
  EXPECT_EQ(Count(page, "<svg"), 5u);
  EXPECT_NE(page.find("ATE RMSE (Sim(3), m)"), std::string::npos);
  EXPECT_NE(page.find("8 keyframes, 1 accepted loop closures"), std::string::npos);
  EXPECT_NE(page.find("<td>forward</td>"), std::string::npos);
  // Nothing is fetched: no remote URL, no external script or style sheet.
  EXPECT_EQ(page.find("src=\"http"), std::string::npos);
  EXPECT_EQ(page.find("<link"), std::string::npos);
  if (ReportHasViewer()) {
    EXPECT_EQ(s.viewer, true);
    EXPECT_NE(page.find("Showing 1000 of 3000 points (every 3th)"), std::string::npos);
    EXPECT_NE(page.find("OrbitControls"), std::string::npos);
  } else {
    EXPECT_NE(page.find("this build has no three.js"), std::string::npos);
  }
}

TEST(RunReport, BadInputIsNamed) {
  const auto dir = MakeRun("report_bad");
  ReportOptions o;
  o.run_dir = dir;
  o.ground_truth = dir / "missing.tum";
  EXPECT_THROW(WriteRunReport(o), Error);
  std::filesystem::remove(dir / "run.json");
  o.ground_truth.clear();
  try {
    WriteRunReport(o);
    FAIL() << "a folder without run.json";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("run.json: not found"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "report.html"));
}

// Debian's headless chromium opens the page: no script error, the viewer reports ready, and its
// canvas holds a picture (pixels other than the background inside the viewer's box).
TEST(RunReport, HeadlessChromiumRendersTheViewerWithoutErrors) {
  if (!ReportHasViewer()) GTEST_SKIP() << "this build has no three.js (libjs-three): nothing to render";
  int status = 0;
  testing::RunShellCommand("chromium --version", &status);
  if (status != 0) GTEST_SKIP() << "chromium is not installed (scripts/install-deps.sh installs it)";
  const auto dir = MakeRun("report_browser");
  ReportOptions o;
  o.run_dir = dir;
  WriteRunReport(o);
  const std::string flags =
      "chromium --headless=new --no-sandbox --disable-gpu --use-angle=swiftshader --enable-unsafe-swiftshader "
      "--hide-scrollbars --window-size=1200,2600 --virtual-time-budget=15000 ";
  const std::string url = "file://" + std::filesystem::absolute(dir / "report.html").string();
  const std::string dom = testing::RunShellCommand(flags + "--dump-dom " + url, &status);
  ASSERT_EQ(status, 0) << dom;
  EXPECT_NE(dom.find("data-viewer=\"ready\""), std::string::npos) << dom.substr(0, 600);
  EXPECT_NE(dom.find("data-errors=\"0\""), std::string::npos) << dom.substr(0, 600);
  const auto shot = dir / "shot.png";
  const std::string log = testing::RunShellCommand(flags + "--screenshot=" + shot.string() + " " + url, &status);
  ASSERT_EQ(status, 0) << log;
  const cv::Mat image = cv::imread(shot.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(image.empty()) << log;
  // The viewer's box: the pixels of its background colour (#1e1e24; BGR 36, 30, 30).
  int x0 = image.cols, y0 = image.rows, x1 = -1, y1 = -1;
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) {
      const cv::Vec3b p = image.at<cv::Vec3b>(y, x);
      if (std::abs(p[0] - 36) <= 2 && std::abs(p[1] - 30) <= 2 && std::abs(p[2] - 30) <= 2) {
        x0 = std::min(x0, x);
        y0 = std::min(y0, y);
        x1 = std::max(x1, x);
        y1 = std::max(y1, y);
      }
    }
  }
  ASSERT_GT(x1 - x0, 200) << "no viewer box in the screenshot";
  ASSERT_GT(y1 - y0, 200) << "no viewer box in the screenshot";
  int64_t drawn = 0, total = 0;
  for (int y = y0; y <= y1; ++y) {
    for (int x = x0; x <= x1; ++x) {
      const cv::Vec3b p = image.at<cv::Vec3b>(y, x);
      ++total;
      if (std::abs(p[0] - 36) + std::abs(p[1] - 30) + std::abs(p[2] - 30) > 30) ++drawn;
    }
  }
  EXPECT_GT(drawn, total / 200) << drawn << " of " << total << " viewer pixels drawn";
  std::printf("viewer: %lld of %lld pixels drawn (%s)\n", static_cast<long long>(drawn), static_cast<long long>(total),
              shot.string().c_str());
}

}  // namespace
}  // namespace scal3r
