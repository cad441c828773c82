// `scal3r run --checkpoint-every N` / `--resume`: a run killed with SIGKILL at random moments (also
// while it resumes) or stopped with SIGINT, then resumed with the same command line, ends with the
// outputs of the uninterrupted run, byte for byte (CPU, one thread, synchronous global solves, loop
// closure and pose-graph retirements on). Checkpoints change no output; a resume with other options
// or without a checkpoint is refused with exit 2 and touches nothing, as is a new run in a folder
// with a checkpoint; a finished run removes its checkpoint. The committed demonstration model on a
// rendered ring route that revisits its start.
#include <signal.h>

#include <chrono>
#include <fstream>
#include <random>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

namespace fs = std::filesystem;
const fs::path kModel = fs::path(SCAL3R_SOURCE_DIR) / "models" / "scal3r-synth.safetensors";
constexpr int kFrames = 120;

std::vector<std::string> Args(const fs::path& out, const std::vector<std::string>& extra = {}) {
  std::vector<std::string> args = {"run", "--input",
                                   "synth:indoor?seed=7&frames=" + std::to_string(kFrames) +
                                       "&fps=10&size=128x96&route=ring&speed=5",
                                   "--out", out.string(), "--threads", "1", "--sync-global-solves",
                                   "--loop-gap", "30", "--loop-threshold", "0.2", "--pgo-full-views", "12"};
  args.insert(args.end(), extra.begin(), extra.end());
  return args;
}

int Rows(const fs::path& file) {
  std::ifstream in(file);
  int n = 0;
  for (std::string line; std::getline(in, line);) ++n;
  return n;
}

// Waits until `file` has `rows` lines (or 120 s pass).
void WaitForRows(const fs::path& file, int rows) {
  const auto t0 = std::chrono::steady_clock::now();
  while (Rows(file) < rows && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
}

const char* const kOutputs[] = {"trajectory.tum", "keyframes.txt", "points.ply", "cameras.json"};

void ExpectSameOutputs(const fs::path& want, const fs::path& got, const std::string& what) {
  for (const char* name : kOutputs) {
    ASSERT_TRUE(fs::exists(got / name)) << what << ": no " << name;
    EXPECT_TRUE(ReadFileToString(want / name) == ReadFileToString(got / name)) << what << ": " << name << " differs";
  }
  const nlohmann::json run = nlohmann::json::parse(ReadFileToString(got / "run.json"));
  EXPECT_EQ(run["summary"]["frames"], kFrames) << what;
  EXPECT_EQ(run["frames"].size(), static_cast<size_t>(kFrames)) << what;
  EXPECT_FALSE(run["summary"]["interrupted"].get<bool>()) << what;
  EXPECT_FALSE(fs::exists(got / "checkpoint.bin")) << what << ": a finished run keeps its checkpoint";
  EXPECT_FALSE(fs::exists(got / ".points.spool") || fs::exists(got / ".frames.spool")) << what << ": spools left";
}

class RunResume : public ::testing::Test {
 protected:
  // The uninterrupted run, without and with checkpoints (the same outputs), once for the suite.
  static void SetUpTestSuite() {
    if (!fs::exists(kModel)) return;
    dir_ = testing::MakeTempDir("run_resume");
    const testing::CliResult plain = testing::RunScal3r(Args(dir_ / "plain"), dir_);
    ASSERT_EQ(plain.exit_code, 0) << plain.err;
    const testing::CliResult full = testing::RunScal3r(Args(dir_ / "full", {"--checkpoint-every", "6"}), dir_);
    ASSERT_EQ(full.exit_code, 0) << full.err;
  }
  static void TearDownTestSuite() {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  void SetUp() override {
    if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " is not committed (models/README.md)";
    ASSERT_TRUE(fs::exists(dir_ / "full" / "run.json")) << "the uninterrupted run failed";
  }
  static fs::path dir_;
};
fs::path RunResume::dir_;

TEST_F(RunResume, CheckpointsChangeNoOutput) {
  ExpectSameOutputs(dir_ / "plain", dir_ / "full", "with checkpoints");
  const nlohmann::json run = nlohmann::json::parse(ReadFileToString(dir_ / "full" / "run.json"));
  EXPECT_EQ(run["summary"]["checkpoints"], kFrames / 6);
  // The route closes loops and retires views: the checkpoints hold the loop index and a skeleton.
  EXPECT_GT(run["summary"]["loops"].get<int>(), 0);
  EXPECT_LT(run["summary"]["pose_graph_views"].get<int>(), kFrames);
}

TEST_F(RunResume, KilledAtRandomMomentsResumesToTheSameOutputs) {
  std::mt19937 rng(5);
  std::uniform_int_distribution<int> row(2, kFrames - 2);
  int resumed = 0;
  for (int k = 0; k < 4; ++k) {
    const fs::path out = dir_ / ("kill" + std::to_string(k));
    const std::vector<std::string> args = Args(out, {"--checkpoint-every", "6"});
    const int first = row(rng);
    pid_t pid = testing::SpawnScal3r(args, {}, dir_, "kill" + std::to_string(k));
    WaitForRows(out / "trajectory.tum", first);
    ::kill(pid, SIGKILL);
    testing::WaitForExit(pid, 60.0);
    std::string what = "killed at row " + std::to_string(first);
    std::vector<std::string> resume = args;
    resume.push_back("--resume");
    if (!fs::exists(out / "checkpoint.bin")) {
      EXPECT_LT(first, 7) << what << ": no checkpoint after frame 6";
      continue;
    }
    if (k % 2 == 1) {
      // Killed again while resuming, a few frames later.
      pid = testing::SpawnScal3r(resume, {}, dir_, "again" + std::to_string(k));
      WaitForRows(out / "trajectory.tum", std::min(first + 8, kFrames - 1));
      ::kill(pid, SIGKILL);
      testing::WaitForExit(pid, 60.0);
      what += " and again while resuming";
      if (!fs::exists(out / "checkpoint.bin")) continue;  // the resume had finished
    }
    const testing::CliResult r = testing::RunScal3r(resume, dir_);
    ASSERT_EQ(r.exit_code, 0) << what << "\n" << r.err;
    ExpectSameOutputs(dir_ / "full", out, what);
    const nlohmann::json run = nlohmann::json::parse(ReadFileToString(out / "run.json"));
    EXPECT_GE(run["summary"]["resumes"].get<int>(), 1) << what;
    ++resumed;
  }
  EXPECT_GE(resumed, 2);
}

TEST_F(RunResume, InterruptedRunResumesAndBadResumesAreRefused) {
  const fs::path out = dir_ / "interrupted";
  const std::vector<std::string> args = Args(out, {"--checkpoint-every", "25"});
  const pid_t pid = testing::SpawnScal3r(args, {}, dir_, "interrupted");
  WaitForRows(out / "trajectory.tum", 40);
  ::kill(pid, SIGINT);
  ASSERT_EQ(testing::WaitForExit(pid, 60.0), 0);
  // The interrupt wrote the outputs so far and a checkpoint at the frame it stopped after.
  const nlohmann::json stopped = nlohmann::json::parse(ReadFileToString(out / "run.json"));
  ASSERT_TRUE(stopped["summary"]["interrupted"].get<bool>());
  ASSERT_TRUE(fs::exists(out / "checkpoint.bin"));
  const std::string checkpoint = ReadFileToString(out / "checkpoint.bin");
  const std::string trajectory = ReadFileToString(out / "trajectory.tum");  // the interrupted run's final poses

  // Other options: refused, naming the option; nothing in the folder changes.
  std::vector<std::string> other = Args(out, {"--checkpoint-every", "25", "--kf-window", "6", "--resume"});
  const testing::CliResult refused = testing::RunScal3r(other, dir_);
  EXPECT_EQ(refused.exit_code, 2);
  EXPECT_NE(refused.err.find("kf_window"), std::string::npos) << refused.err;
  EXPECT_TRUE(ReadFileToString(out / "checkpoint.bin") == checkpoint);
  EXPECT_TRUE(ReadFileToString(out / "trajectory.tum") == trajectory);
  ASSERT_TRUE(fs::exists(out / ".points.spool"));
  // No checkpoint: refused, and no folder made.
  const testing::CliResult none = testing::RunScal3r(Args(dir_ / "none", {"--resume"}), dir_);
  EXPECT_EQ(none.exit_code, 2);
  EXPECT_NE(none.err.find("no checkpoint"), std::string::npos) << none.err;
  EXPECT_FALSE(fs::exists(dir_ / "none"));

  // The same command line and --resume: the uninterrupted outputs.
  std::vector<std::string> resume = args;
  resume.push_back("--resume");
  const testing::CliResult r = testing::RunScal3r(resume, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ExpectSameOutputs(dir_ / "full", out, "interrupted at row 40");
  // A finished run has nothing to resume.
  EXPECT_EQ(testing::RunScal3r(resume, dir_).exit_code, 2);

  // A new run in a folder holding an unfinished run's checkpoint is refused (it would replace what
  // --resume can still finish), touching nothing; without the file it runs.
  const fs::path stale = dir_ / "stale";
  fs::create_directories(stale);
  WriteFileAtomically(stale / "checkpoint.bin", checkpoint);
  const testing::CliResult fresh = testing::RunScal3r(Args(stale, {"--max-frames", "5"}), dir_);
  EXPECT_EQ(fresh.exit_code, 2);
  EXPECT_NE(fresh.err.find("checkpoint.bin: an interrupted run can go on here"), std::string::npos) << fresh.err;
  EXPECT_TRUE(ReadFileToString(stale / "checkpoint.bin") == checkpoint);
  EXPECT_FALSE(fs::exists(stale / "groundtruth.tum"));
  fs::remove(stale / "checkpoint.bin");
  EXPECT_EQ(testing::RunScal3r(Args(stale, {"--max-frames", "5"}), dir_).exit_code, 0);
}

}  // namespace
}  // namespace scal3r
