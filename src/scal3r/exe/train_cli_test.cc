// `scal3r train` end to end on a generated TartanAir sequence (original layout: image_left/,
// depth_left/, pose_left.txt) with the tiny CUT3R fixture model ($SCAL3R_CUT3R_FIXTURE, default
// ../shared/fixtures/cut3r_tiny): the loss on a fixed batch goes down, an interrupted run resumed
// from its checkpoint ends bit for bit where the uninterrupted one does, the result runs in
// `scal3r run`, and bad data is a named error.
#include <cmath>
#include <fstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/io/npy.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

// A camera 1.6 m above a textured ground plane (NED: z down), moving forward 0.4 m per frame with
// a little sway and yaw, pitched down by 10 degrees; 640 x 480 with TartanAir's intrinsics.
void WriteSequence(const std::filesystem::path& dir, int frames) {
  std::filesystem::create_directories(dir / "image_left");
  std::filesystem::create_directories(dir / "depth_left");
  std::ofstream poses(dir / "pose_left.txt");
  const int W = 640, H = 480;
  for (int i = 0; i < frames; ++i) {
    const Eigen::Vector3d c(0.4 * i, 0.1 * std::sin(0.7 * i), -1.6);
    const Eigen::Quaterniond q = Eigen::AngleAxisd(0.05 * std::sin(0.5 * i), Eigen::Vector3d::UnitZ()) *
                                 Eigen::AngleAxisd(-10.0 * M_PI / 180.0, Eigen::Vector3d::UnitY());
    poses << c.x() << " " << c.y() << " " << c.z() << " " << q.x() << " " << q.y() << " " << q.z() << " " << q.w() << "\n";
    const Eigen::Matrix3d R = q.toRotationMatrix();
    cv::Mat image(H, W, CV_8UC3);
    std::vector<float> depth(static_cast<size_t>(W) * H);
    for (int v = 0; v < H; ++v) {
      for (int u = 0; u < W; ++u) {
        const Eigen::Vector3d cam((u - 320.0) / 320.0, (v - 240.0) / 320.0, 1.0);  // OpenCV ray, z = 1
        const Eigen::Vector3d ray = R * Eigen::Vector3d(cam.z(), cam.x(), cam.y());  // body x fwd, y right, z down
        double d = 10000.0;
        cv::Vec3b colour(235, 190, 140);  // sky (BGR)
        if (ray.z() > 1e-3) {
          d = (0.0 - c.z()) / ray.z();
          if (d < 1000.0) {
            const Eigen::Vector3d p = c + d * ray;
            colour = cv::Vec3b(static_cast<uint8_t>(128 + 100 * std::sin(p.x() * 2.1)),
                               static_cast<uint8_t>(128 + 100 * std::sin(p.y() * 3.3 + p.x())),
                               static_cast<uint8_t>(128 + 90 * std::cos(p.x() * 0.7 - p.y() * 1.9)));
          } else {
            d = 10000.0;
          }
        }
        depth[static_cast<size_t>(v) * W + u] = static_cast<float>(d);
        image.at<cv::Vec3b>(v, u) = colour;
      }
    }
    char stem[16];
    std::snprintf(stem, sizeof(stem), "%06d", i);
    cv::imwrite((dir / "image_left" / (std::string(stem) + "_left.png")).string(), image);
    WriteNpy(dir / "depth_left" / (std::string(stem) + "_left_depth.npy"), {H, W}, depth);
  }
}

class TrainCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    weights_ = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
    SCAL3R_SKIP_IF_MISSING(weights_);
    dir_ = testing::MakeTempDir("train_cli");
    WriteSequence(dir_ / "data" / "scene" / "Easy" / "P000", 10);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::vector<std::string> Args(const std::string& out) const {
    return {"train", "--data", (dir_ / "data").string(), "--init", weights_.string(), "--out", (dir_ / out).string(),
            "--resolution", "64x48", "--batch", "2", "--samples-per-epoch", "8", "--epochs", "6", "--warmup-epochs", "1",
            "--lr", "1e-3", "--no-repeat", "--no-augment", "--threads", "2", "--workers", "1"};
  }
  std::filesystem::path dir_, weights_;
};

TEST_F(TrainCliTest, LowersTheLossResumesAndRuns) {
  testing::CliResult r = testing::RunScal3r(Args("full"), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json report = nlohmann::json::parse(ReadFileToString(dir_ / "full" / "train.json"));
  const auto& s = report["summary"];
  EXPECT_EQ(s["steps"].get<int>(), 24);  // 6 epochs x 4 batches
  EXPECT_LT(s["final_eval_loss"].get<double>(), 0.7 * s["initial_eval_loss"].get<double>()) << s.dump();
  EXPECT_GT(s["samples_per_s"].get<double>(), 0.0);
  // One log line per step, with the learning-rate schedule (warm-up, then decreasing), and the
  // validation before and after.
  std::ifstream log(dir_ / "full" / "log.jsonl");
  std::string line;
  std::vector<double> lr, evals;
  while (std::getline(log, line)) {
    const auto j = nlohmann::json::parse(line);
    if (j.contains("eval")) {
      evals.push_back(j["eval"]["loss"].get<double>());
    } else {
      lr.push_back(j["lr"].get<double>());
    }
  }
  ASSERT_EQ(lr.size(), 24u);
  ASSERT_EQ(evals.size(), 2u);
  EXPECT_DOUBLE_EQ(evals[0], s["initial_eval_loss"].get<double>());
  EXPECT_DOUBLE_EQ(evals[1], s["final_eval_loss"].get<double>());
  EXPECT_LT(lr[0], lr[3]);
  EXPECT_GT(lr[4], lr[23]);
  // Interrupted after 10 steps, then resumed: the same final weights, bit for bit.
  auto first = Args("resumed");
  first.push_back("--max-steps");
  first.push_back("10");
  r = testing::RunScal3r(first, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto resume = Args("resumed");
  resume.push_back("--resume");
  r = testing::RunScal3r(resume, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReadFileToString(dir_ / "resumed" / "model.safetensors"), ReadFileToString(dir_ / "full" / "model.safetensors"));
  // The trained file is a complete model for scal3r run.
  r = testing::RunScal3r({"run", "--input", (dir_ / "data" / "scene" / "Easy" / "P000" / "image_left").string(),
                          "--weights", (dir_ / "full" / "model.safetensors").string(), "--out", (dir_ / "run").string(),
                          "--size", "224", "--max-frames", "4", "--threads", "2"},
                         dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(dir_ / "run" / "trajectory.tum"));
}

TEST_F(TrainCliTest, BadDataIsANamedError) {
  const auto seq = dir_ / "data" / "scene" / "Easy" / "P000";
  // A missing depth map.
  std::filesystem::remove(seq / "depth_left" / "000003_left_depth.npy");
  testing::CliResult r = testing::RunScal3r(Args("bad1"), dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("000003_left_depth.npy"), std::string::npos) << r.err;
  // More images than poses.
  std::string poses = ReadFileToString(seq / "pose_left.txt");
  poses = poses.substr(0, poses.rfind('\n', poses.size() - 2) + 1);
  WriteFileAtomically(seq / "pose_left.txt", poses);
  r = testing::RunScal3r(Args("bad2"), dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("pose_left.txt"), std::string::npos) << r.err;
  // No data at all, and nothing to resume.
  auto args = Args("bad3");
  args[2] = (dir_ / "empty").string();
  std::filesystem::create_directories(dir_ / "empty");
  r = testing::RunScal3r(args, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("no TartanAir sequence"), std::string::npos) << r.err;
  args = Args("bad4");
  args.push_back("--resume");
  r = testing::RunScal3r(args, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("nothing to resume"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace scal3r
