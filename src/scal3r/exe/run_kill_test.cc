// kill -9 of `scal3r run` at many moments (seeded: half at random delays over the whole run, model
// loading to the final writes; half inside the view loop at a random trajectory row): every output
// file present afterwards is readable —
// trajectory.tum parses with at most one row per frame, keyframes.txt holds view numbers,
// run.json and cameras.json parse, points.ply's header matches its body, report.html is complete.
// The committed demonstration model on a rendered sequence.
#include <signal.h>

#include <chrono>
#include <fstream>
#include <random>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/io/ply_writer.h"
#include "scal3r/io/run_cameras.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

namespace fs = std::filesystem;
const fs::path kModel = fs::path(SCAL3R_SOURCE_DIR) / "models" / "scal3r-synth.safetensors";
constexpr int kFrames = 40;

// Checks every output that exists; returns how many files were checked.
int CheckOutputs(const fs::path& out, const std::string& what) {
  int checked = 0;
  if (fs::exists(out / "trajectory.tum")) {
    Trajectory t;
    EXPECT_NO_THROW(t = ReadTumTrajectory(out / "trajectory.tum")) << what;
    EXPECT_LE(t.size(), static_cast<size_t>(kFrames)) << what;
    ++checked;
  }
  if (fs::exists(out / "keyframes.txt")) {
    std::ifstream in(out / "keyframes.txt");
    for (std::string line; std::getline(in, line);) {
      EXPECT_FALSE(line.empty() || line.find_first_not_of("0123456789") != std::string::npos)
          << what << ": keyframes.txt line '" << line << "'";
    }
    ++checked;
  }
  if (fs::exists(out / "run.json")) {
    EXPECT_NO_THROW((void)nlohmann::json::parse(ReadFileToString(out / "run.json")).at("summary")) << what;
    ++checked;
  }
  if (fs::exists(out / "cameras.json")) {
    EXPECT_NO_THROW(ReadRunCameras(out / "cameras.json")) << what;
    ++checked;
  }
  if (fs::exists(out / "points.ply")) {
    EXPECT_NO_THROW(ReadPly(out / "points.ply")) << what;
    ++checked;
  }
  if (fs::exists(out / "report.html")) {
    const std::string html = ReadFileToString(out / "report.html");
    EXPECT_NE(html.rfind("</html>"), std::string::npos) << what << ": report.html is cut";
    ++checked;
  }
  return checked;
}

TEST(RunKill, KillNineAtAnyMomentLeavesReadableOutputs) {
  if (!fs::exists(kModel)) GTEST_SKIP() << kModel << " is not committed (models/README.md)";
  const fs::path dir = testing::MakeTempDir("run_kill");
  const auto args = [&](const fs::path& out) {
    return std::vector<std::string>{"run", "--input", "synth:indoor?seed=1001&frames=" + std::to_string(kFrames) + "&fps=10",
                                    "--out", out.string(), "--report", "--threads", "1"};
  };
  // The uninterrupted run: its duration spreads the kills.
  const auto start = std::chrono::steady_clock::now();
  const testing::CliResult full = testing::RunScal3r(args(dir / "full"), dir);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_EQ(full.exit_code, 0) << full.err;
  EXPECT_EQ(CheckOutputs(dir / "full", "the full run"), 6);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> when(0.05 * seconds, 1.05 * seconds);
  int killed_mid_run = 0, files_checked = 0;
  std::uniform_int_distribution<int> row(1, kFrames - 1);
  const auto rows = [](const fs::path& f) {
    std::ifstream in(f);
    int n = 0;
    for (std::string line; std::getline(in, line);) ++n;
    return n;
  };
  for (int k = 0; k < 12; ++k) {
    const fs::path out = dir / ("kill" + std::to_string(k));
    const pid_t pid = testing::SpawnScal3r(args(out), {}, dir, "kill" + std::to_string(k));
    std::string what;
    if (k % 2 == 0) {
      // At a random moment of the whole run (loading, the loop, the final writes).
      const double delay = when(rng);
      std::this_thread::sleep_for(std::chrono::duration<double>(delay));
      what = "killed after " + std::to_string(delay) + " s";
    } else {
      // Inside the loop, once the trajectory has a random number of rows (load does not shift it).
      const int target = row(rng);
      const auto t0 = std::chrono::steady_clock::now();
      while (rows(out / "trajectory.tum") < target && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120)) {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
      what = "killed at row " + std::to_string(target);
    }
    const bool running = ::kill(pid, SIGKILL) == 0;
    const int code = testing::WaitForExit(pid, 60.0);
    if (running && code == -SIGKILL) ++killed_mid_run;
    files_checked += CheckOutputs(out, what);
  }
  // Every loop kill lands mid-run with at least trajectory.tum and keyframes.txt present.
  EXPECT_GE(killed_mid_run, 6);
  EXPECT_GE(files_checked, 12);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace scal3r
