// `scal3r train` as a group of processes on 127.0.0.1 (c10d, Gloo, TCPStore), each started with
// torchrun's environment: two processes with batch 2 train what one process with batch 4 trains
// over the same sample order; the group resumes; a killed rank, a rank that fails and a missing
// rank end the others with errors naming the rank, in bounded time. The model is the committed
// demonstration model's (relative-pose stage), on a generated TartanAir sequence.
#include <signal.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/exe/tartanair_testing.h"
#include "scal3r/io/checkpoint.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

namespace fs = std::filesystem;
const fs::path kModel = fs::path(SCAL3R_SOURCE_DIR) / "models" / "scal3r-synth.safetensors";

// The largest absolute difference between the float32 tensors of two model files (same keys).
double MaxDifference(const fs::path& a, const fs::path& b) {
  const Checkpoint ca = LoadCheckpoint(a), cb = LoadCheckpoint(b);
  double worst = 0.0;
  size_t compared = 0;
  for (const CheckpointTensor& ta : ca.tensors) {
    const CheckpointTensor* tb = cb.FindTensor(ta.key);
    EXPECT_NE(tb, nullptr) << ta.key;
    if (tb == nullptr) continue;
    EXPECT_EQ(ta.view.shape, tb->view.shape) << ta.key;
    for (int64_t i = 0; i < ta.view.numel(); ++i) {
      worst = std::max(worst, std::abs(ta.view.ElementAsDouble(i) - tb->view.ElementAsDouble(i)));
    }
    ++compared;
  }
  EXPECT_GT(compared, 10u);
  return worst;
}

std::vector<nlohmann::json> StepLines(const fs::path& log) {
  std::vector<nlohmann::json> steps;
  std::ifstream in(log);
  for (std::string line; std::getline(in, line);) {
    const auto j = nlohmann::json::parse(line);
    if (!j.contains("eval")) steps.push_back(j);
  }
  return steps;
}

class TrainDistCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " is not committed (models/README.md)";
    dir_ = testing::MakeTempDir("train_dist_cli");
    testing::WriteTartanAirSequence(dir_ / "data" / "scene" / "Easy" / "P000", 12);
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  std::vector<std::string> Args(const std::string& out, int batch, int steps) const {
    return {"train", "--data", (dir_ / "data").string(), "--init", kModel.string(), "--out", (dir_ / out).string(),
            "--resolution", "64x48", "--batch", std::to_string(batch), "--samples-per-epoch", "16", "--epochs", "4",
            "--warmup-epochs", "1", "--lr", "1e-3", "--no-repeat", "--no-augment", "--threads", "1", "--workers", "0",
            "--seed", "3", "--max-steps", std::to_string(steps)};
  }
  // Starts `world` ranks of `args`; returns their pids.
  std::vector<pid_t> Group(int world, int port, std::vector<std::string> args, const std::string& tag,
                           const std::vector<std::vector<std::string>>& extra = {}, const std::vector<int>& which = {}) {
    args.push_back("--dist-timeout");
    args.push_back("120");
    std::vector<pid_t> pids;
    for (int r = 0; r < world; ++r) {
      if (!which.empty() && std::find(which.begin(), which.end(), r) == which.end()) continue;
      // extra[r]: flag / value pairs replacing the value of that flag for rank r.
      std::vector<std::string> a = args;
      for (size_t k = 0; static_cast<size_t>(r) < extra.size() && k + 1 < extra[r].size(); k += 2) {
        const auto it = std::find(a.begin(), a.end(), extra[r][k]);
        EXPECT_TRUE(it != a.end()) << extra[r][k];
        if (it == a.end()) continue;
        *(it + 1) = extra[r][k + 1];
      }
      pids.push_back(testing::SpawnScal3r(a, {"RANK=" + std::to_string(r), "WORLD_SIZE=" + std::to_string(world),
                                              "LOCAL_RANK=" + std::to_string(r), "MASTER_ADDR=127.0.0.1",
                                              "MASTER_PORT=" + std::to_string(port)},
                                          dir_, tag + std::to_string(r)));
    }
    return pids;
  }
  std::string Err(const std::string& tag) const { return ReadFileToString(dir_ / (tag + ".err")); }
  fs::path dir_;
};

TEST_F(TrainDistCliTest, TwoProcessesTrainWhatOneTrainsWithTheirGlobalBatch) {
  // One process, batch 4; two processes, batch 2 each (one global batch of 4); the control: one
  // process with batch 2 (other samples per step).
  testing::CliResult r = testing::RunScal3r(Args("one4", 4, 3), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = testing::RunScal3r(Args("one2", 2, 3), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (pid_t pid : Group(2, testing::FreeLoopbackPort(), Args("two2", 2, 3), "two2_")) {
    EXPECT_EQ(testing::WaitForExit(pid, 600.0), 0) << Err("two2_0") << Err("two2_1");
  }
  // The same samples and the same averaged gradients: the trained tensors agree up to float32
  // summation order (the batch-4 gradient sums 4 samples at once, the group sums 2 + 2 and divides
  // in the all-reduce; AdamW's normalised first steps can turn a 1e-7 gradient difference into a
  // ~lr-sized step only where a gradient is ~0). The control moves the tensors by lr-sized steps.
  const double group_vs_one = MaxDifference(dir_ / "two2" / "model.safetensors", dir_ / "one4" / "model.safetensors");
  const double control = MaxDifference(dir_ / "one2" / "model.safetensors", dir_ / "one4" / "model.safetensors");
  std::printf("max |two2 - one4| = %.3g, max |one2 - one4| = %.3g\n", group_vs_one, control);
  EXPECT_LT(group_vs_one, 2e-5);
  EXPECT_GT(control, 5e-4);
  // Rank 0 alone wrote the log: one line per step with the loss as the mean over the ranks, which
  // is the batch-4 loss; train.json records the group.
  const auto two = StepLines(dir_ / "two2" / "log.jsonl"), one = StepLines(dir_ / "one4" / "log.jsonl");
  ASSERT_EQ(two.size(), 3u);
  ASSERT_EQ(one.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_NEAR(two[i]["loss"].get<double>(), one[i]["loss"].get<double>(), 1e-4 * one[i]["loss"].get<double>()) << i;
    EXPECT_TRUE(two[i].contains("allreduce_s"));
    // Clipping (at 1.0) was active: the norm it clipped is the averaged gradient's, the same as
    // the batch-4 gradient's.
    EXPECT_GT(one[i]["grad_norm"].get<double>(), 1.0) << i;
    EXPECT_NEAR(two[i]["grad_norm"].get<double>(), one[i]["grad_norm"].get<double>(),
                1e-4 * one[i]["grad_norm"].get<double>()) << i;
    EXPECT_EQ(two[i]["step"], one[i]["step"]);
  }
  const auto report = nlohmann::json::parse(ReadFileToString(dir_ / "two2" / "train.json"));
  EXPECT_EQ(report["summary"]["world_size"].get<int>(), 2);
  EXPECT_EQ(report["options"]["dist"]["global_batch"].get<int>(), 4);
  EXPECT_EQ(report["options"]["dist"]["backend"].get<std::string>(), "gloo");
  EXPECT_NE(ReadFileToString(dir_ / "two2_0.out").find("scal3r train: 3 steps"), std::string::npos);
  EXPECT_NE(ReadFileToString(dir_ / "two2_1.out").find("scal3r train: rank 1 of 2"), std::string::npos);
  EXPECT_EQ(ReadFileToString(dir_ / "two2_1.out").find("outputs in"), std::string::npos);

  // The group stopped after 2 steps and resumed (rank 1 reads rank 0's checkpoint through the
  // group, from its own --out that holds nothing) ends where the uninterrupted group does.
  const int port = testing::FreeLoopbackPort();
  for (pid_t pid : Group(2, port, Args("resumed", 2, 2), "first_", {{}, {"--out", (dir_ / "rank1").string()}})) {
    EXPECT_EQ(testing::WaitForExit(pid, 600.0), 0) << Err("first_0") << Err("first_1");
  }
  EXPECT_FALSE(fs::exists(dir_ / "rank1")) << "rank 1 wrote its --out";
  auto resume = Args("resumed", 2, 3);
  resume.push_back("--resume");
  for (pid_t pid : Group(2, testing::FreeLoopbackPort(), resume, "resume_", {{}, {"--out", (dir_ / "rank1").string()}})) {
    EXPECT_EQ(testing::WaitForExit(pid, 600.0), 0) << Err("resume_0") << Err("resume_1");
  }
  EXPECT_EQ(ReadFileToString(dir_ / "resumed" / "model.safetensors"), ReadFileToString(dir_ / "two2" / "model.safetensors"));
  // One process cannot resume what a group of two wrote.
  auto alone = Args("resumed", 4, 4);
  alone.push_back("--resume");
  r = testing::RunScal3r(alone, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("resume with WORLD_SIZE=2"), std::string::npos) << r.err;
}

TEST_F(TrainDistCliTest, AKilledRankEndsTheOtherNamingIt) {
  const auto pids = Group(2, testing::FreeLoopbackPort(), Args("killed", 2, 100000), "killed_");
  // Wait for rank 0's fifth step line (after the first epoch's checkpoint), then kill -9 rank 1.
  const auto start = std::chrono::steady_clock::now();
  while (StepLines(dir_ / "killed" / "log.jsonl").size() < 5 &&
         std::chrono::steady_clock::now() - start < std::chrono::seconds(300)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_GE(StepLines(dir_ / "killed" / "log.jsonl").size(), 5u) << Err("killed_0") << Err("killed_1");
  kill(pids[1], SIGKILL);
  const auto killed = std::chrono::steady_clock::now();
  EXPECT_EQ(testing::WaitForExit(pids[0], 120.0), 1) << Err("killed_0");
  EXPECT_EQ(testing::WaitForExit(pids[1], 10.0), -SIGKILL);
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count(), 60.0);
  const std::string err = Err("killed_0");
  EXPECT_NE(err.find("rank 0 of 2: all-reduce failed"), std::string::npos) << err;
  EXPECT_NE(err.find("rank 1 has stopped"), std::string::npos) << err;
  // What rank 0 saved before stays loadable.
  EXPECT_NO_THROW(LoadCheckpoint(dir_ / "killed" / "model.safetensors"));
}

TEST_F(TrainDistCliTest, ARankWithBadDataIsQuotedAndAMissingRankTimesOut) {
  // Rank 1 is given a data folder that does not exist: it exits 2 naming it, rank 0 exits 1 quoting it.
  const fs::path missing = dir_ / "no_such_data";
  const auto pids = Group(2, testing::FreeLoopbackPort(), Args("bad", 2, 3), "bad_", {{}, {"--data", missing.string()}});
  EXPECT_EQ(testing::WaitForExit(pids[1], 300.0), 2) << Err("bad_1");
  EXPECT_EQ(testing::WaitForExit(pids[0], 300.0), 1) << Err("bad_0");
  EXPECT_NE(Err("bad_1").find(missing.string()), std::string::npos) << Err("bad_1");
  EXPECT_NE(Err("bad_0").find("rank 1 ended with an error"), std::string::npos) << Err("bad_0");
  EXPECT_NE(Err("bad_0").find(missing.string()), std::string::npos) << Err("bad_0");

  // Only rank 0 of 2 is started: the rendezvous ends within its timeout, naming the address, and
  // nothing is written.
  const int port = testing::FreeLoopbackPort();
  auto args = Args("alone", 2, 3);
  args.push_back("--dist-timeout");  // the flag wins over the environment's defaults
  args.push_back("3");
  const auto start = std::chrono::steady_clock::now();
  const pid_t pid = testing::SpawnScal3r(args, {"RANK=0", "WORLD_SIZE=2", "MASTER_PORT=" + std::to_string(port)}, dir_,
                                         "alone");
  EXPECT_EQ(testing::WaitForExit(pid, 120.0), 1) << Err("alone");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 60.0);
  EXPECT_NE(Err("alone").find("rank 0 of 2: rendezvous at 127.0.0.1:" + std::to_string(port) + " failed"),
            std::string::npos)
      << Err("alone");
  EXPECT_FALSE(fs::exists(dir_ / "alone"));
}

}  // namespace
}  // namespace scal3r
