// `scal3r train` end to end on a generated TartanAir sequence (original layout: image_left/,
// depth_left/, pose_left.txt) with the tiny CUT3R fixture model ($SCAL3R_CUT3R_FIXTURE, default
// ../shared/fixtures/cut3r_tiny): the loss on a fixed batch goes down, an interrupted run resumed
// from its checkpoint ends bit for bit where the uninterrupted one does, the result runs in
// `scal3r run`, and bad data is a named error.
#include <signal.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <thread>
#include <fstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/exe/tartanair_testing.h"
#include "scal3r/io/npy.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

class TrainCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    weights_ = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
    SCAL3R_SKIP_IF_MISSING(weights_);
    dir_ = testing::MakeTempDir("train_cli");
    testing::WriteTartanAirSequence(dir_ / "data" / "scene" / "Easy" / "P000", 10);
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

// --precision bf16 on the CPU (oneDNN autocast): the loss falls as in float32, the weights differ
// from float32's (it did run in bfloat16), the file records it; fp16 is refused by name.
TEST_F(TrainCliTest, Bf16OnTheCpuLowersTheLossToo) {
  auto args = Args("bf16");
  args.insert(args.end(), {"--precision", "bf16", "--max-steps", "12"});
  testing::CliResult r = testing::RunScal3r(args, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json report = nlohmann::json::parse(ReadFileToString(dir_ / "bf16" / "train.json"));
  const auto& s = report["summary"];
  EXPECT_EQ(s["steps"].get<int>(), 12);
  EXPECT_LT(s["final_eval_loss"].get<double>(), 0.8 * s["initial_eval_loss"].get<double>()) << s.dump();
  EXPECT_EQ(report["options"]["precision"], "bf16") << report.dump();
  auto fp32 = Args("fp32");
  fp32.insert(fp32.end(), {"--max-steps", "12"});
  r = testing::RunScal3r(fp32, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(ReadFileToString(dir_ / "bf16" / "model.safetensors"), ReadFileToString(dir_ / "fp32" / "model.safetensors"));
  auto fp16 = Args("fp16");
  fp16.insert(fp16.end(), {"--precision", "fp16"});
  r = testing::RunScal3r(fp16, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("fp16"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "fp16" / "model.safetensors"));
}

// SIGTERM (or Ctrl-C) finishes the step, saves and exits 0; --resume continues from there.
TEST_F(TrainCliTest, ASignalSavesAndResumeContinues) {
  auto args = Args("stopped");
  *(std::find(args.begin(), args.end(), "--epochs") + 1) = "1000";
  const pid_t pid = testing::SpawnScal3r(args, {}, dir_, "stopped");
  const auto log = dir_ / "stopped" / "log.jsonl";
  const auto steps = [&] {
    int n = 0;
    std::ifstream in(log);
    for (std::string line; std::getline(in, line);) n += line.find("\"eval\"") == std::string::npos ? 1 : 0;
    return n;
  };
  const auto start = std::chrono::steady_clock::now();
  while (steps() < 3 && std::chrono::steady_clock::now() - start < std::chrono::seconds(300)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(steps(), 3);
  kill(pid, SIGTERM);
  EXPECT_EQ(testing::WaitForExit(pid, 120.0), 0) << ReadFileToString(dir_ / "stopped.err");
  const nlohmann::json report = nlohmann::json::parse(ReadFileToString(dir_ / "stopped" / "train.json"));
  EXPECT_TRUE(report["summary"]["interrupted"].get<bool>());
  const int saved = report["summary"]["steps"].get<int>();
  EXPECT_EQ(saved, steps());  // the checkpoint holds every logged step
  EXPECT_NE(ReadFileToString(dir_ / "stopped.out").find("interrupted; saved at step"), std::string::npos);
  auto resume = args;
  resume.insert(resume.end(), {"--resume", "--max-steps", std::to_string(saved + 2)});
  const testing::CliResult r = testing::RunScal3r(resume, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(ReadFileToString(dir_ / "stopped" / "train.json"))["summary"]["steps"].get<int>(),
            saved + 2);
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
