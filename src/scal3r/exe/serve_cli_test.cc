// `scal3r run --serve`: the live view of a real run (the embedded model on a synth: input) read on
// loopback with httplib's client, a bounded number of requests; the streamed final poses are the
// trajectory the run wrote; a port in use is a named error before anything is written.
#include <signal.h>
#include <sys/types.h>

#include <chrono>
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/report/report_page.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

// After Eigen (through trajectory_io.h): the resolver header it pulls in defines `_res`, a name
// Eigen uses.
#include <httplib.h>

namespace scal3r {
namespace {

// The run in the background (a subshell waits for it and records its exit code); its stderr is
// polled for the live view's address and the progress.
struct BackgroundRun {
  pid_t pid = -1;
  std::filesystem::path out, err, rc;

  BackgroundRun(const std::vector<std::string>& args, const std::filesystem::path& dir, const std::string& name) {
    out = dir / (name + ".out");
    err = dir / (name + ".err");
    rc = dir / (name + ".rc");
    std::string command = testing::ShellQuote(SCAL3R_BINARY);
    for (const auto& a : args) command += " " + testing::ShellQuote(a);
    const auto pid_file = dir / (name + ".pid");
    command = "( " + command + " > " + testing::ShellQuote(out.string()) + " 2> " + testing::ShellQuote(err.string()) +
              " & echo $! > " + testing::ShellQuote(pid_file.string()) + "; wait $!; echo $? > " +
              testing::ShellQuote(rc.string() + ".tmp") + "; mv " + testing::ShellQuote(rc.string() + ".tmp") + " " +
              testing::ShellQuote(rc.string()) + " ) > /dev/null 2>&1 &";
    if (std::system(command.c_str()) != 0) return;
    for (int i = 0; i < 100 && !std::filesystem::exists(pid_file); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    const std::string text = std::filesystem::exists(pid_file) ? ReadFileToString(pid_file) : std::string();
    if (!text.empty()) pid = static_cast<pid_t>(std::stol(text));
  }
  ~BackgroundRun() { Kill(); }

  // Whether stderr came to hold `text` within `timeout_s` (false once the run ended without it).
  bool WaitFor(const std::string& text, double timeout_s) const {
    for (auto start = std::chrono::steady_clock::now();
         std::chrono::steady_clock::now() - start < std::chrono::duration<double>(timeout_s);) {
      if (std::filesystem::exists(err) && ReadFileToString(err).find(text) != std::string::npos) return true;
      if (!Alive()) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return false;
  }
  // The exit code once the run ended (within `timeout_s`), else -1.
  int ExitCode(double timeout_s) const {
    for (auto start = std::chrono::steady_clock::now();
         std::chrono::steady_clock::now() - start < std::chrono::duration<double>(timeout_s);) {
      if (std::filesystem::exists(rc)) return std::stoi(ReadFileToString(rc));
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return -1;
  }

  // The port from "live view: http://127.0.0.1:PORT/", waiting up to `timeout_s`.
  int Port(double timeout_s) const {
    const std::regex url("live view: http://127\\.0\\.0\\.1:([0-9]+)/");
    for (auto start = std::chrono::steady_clock::now();
         std::chrono::steady_clock::now() - start < std::chrono::duration<double>(timeout_s);) {
      std::smatch m;
      const std::string text = std::filesystem::exists(err) ? ReadFileToString(err) : std::string();
      if (std::regex_search(text, m, url)) return std::stoi(m[1]);
      if (!Alive()) return -1;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return -1;
  }
  bool Alive() const { return pid > 0 && kill(pid, 0) == 0; }
  void Kill() {
    if (!Alive()) return;
    kill(pid, SIGTERM);
    for (int i = 0; i < 100 && Alive(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
};

TEST(ServeCli, TheLiveViewStreamsTheRunAndItsFinalPoses) {
  const auto dir = testing::MakeTempDir("serve_cli");
  const auto out = dir / "run";
  // Lingers after the run so that the report can be fetched; the test stops it.
  BackgroundRun run({"run", "--input", "synth:indoor?seed=9&frames=16&size=96x64", "--out", out.string(), "--report",
                     "--serve", "0", "--serve-linger", "120"},
                    dir, "run");
  ASSERT_GT(run.pid, 0);
  const int port = run.Port(120);
  ASSERT_GT(port, 0) << ReadFileToString(run.err);

  // While it lingers, a second run on the same port: exit 2 naming the address, nothing written.
  const auto second = dir / "second";
  const testing::CliResult busy = testing::RunScal3r(
      {"run", "--input", "synth:indoor?seed=9&frames=4&size=96x64", "--out", second.string(), "--serve",
       std::to_string(port)},
      dir);
  EXPECT_EQ(busy.exit_code, 2) << busy.err;
  EXPECT_NE(busy.err.find("127.0.0.1:" + std::to_string(port)), std::string::npos) << busy.err;
  EXPECT_FALSE(std::filesystem::exists(second / "trajectory.tum"));

  // The stream from the start to `done` (the run's whole life), then the page and the report.
  httplib::Client client("127.0.0.1", port);
  client.set_read_timeout(300, 0);
  std::string stream;
  client.Get("/events", [&](const char* d, size_t n) {
    stream.append(d, n);
    const size_t done = stream.find("event: done\n");
    return done == std::string::npos || stream.find("\n\n", done) == std::string::npos;
  });
  const auto page = client.Get("/");
  ASSERT_TRUE(page);
  EXPECT_NE(page->body.find("EventSource"), std::string::npos);
  const auto report = client.Get("/report.html");
  ASSERT_TRUE(report);
  EXPECT_EQ(report->status, 200);
  EXPECT_NE(report->body.find("scal3r run report"), std::string::npos);
  run.Kill();
  EXPECT_FALSE(run.Alive());

  int views = 0, keyframes = 0;
  nlohmann::json last_poses, done;
  std::istringstream lines(stream);
  std::string line, type;
  while (std::getline(lines, line)) {
    if (line.rfind("event: ", 0) == 0) type = line.substr(7);
    if (line.rfind("data: ", 0) != 0) continue;
    const nlohmann::json data = nlohmann::json::parse(line.substr(6));
    if (type == "view") ++views;
    if (type == "keyframe") {
      ++keyframes;
      EXPECT_GT(data.at("count").get<int>(), 0);
    }
    if (type == "poses") last_poses = data;
    if (type == "done") done = data;
  }
  EXPECT_EQ(views, 16);
  const std::string keyframe_lines = ReadFileToString(out / "keyframes.txt");
  EXPECT_EQ(keyframes, static_cast<int>(std::count(keyframe_lines.begin(), keyframe_lines.end(), '\n')));
  ASSERT_FALSE(done.is_null()) << stream.substr(0, 500);
  EXPECT_EQ(done.at("summary").at("frames").get<int>(), 16);
  EXPECT_TRUE(done.at("report").get<bool>());
  // The last poses event is the trajectory written (float32 positions).
  const Trajectory t = ReadTumTrajectory(out / "trajectory.tum");
  ASSERT_EQ(t.size(), 16u);
  const std::vector<float> p = Base64DecodeFloats(last_poses.at("positions").get<std::string>());
  ASSERT_EQ(p.size(), 3 * t.size());
  for (size_t i = 0; i < t.size(); ++i) {
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(p[3 * i + k], t.world_from_cam[i](k, 3), 1e-5 + 1e-6 * std::abs(p[3 * i + k]));
  }
  // A port out of range is bad input.
  const testing::CliResult bad = testing::RunScal3r({"run", "--input", "synth:indoor", "--serve", "70000"}, dir);
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
}

// SIGTERM (as Ctrl-C's SIGINT) in the middle of a long run: it finishes the frame, writes every
// output for the frames done and exits 0; run.json says so.
TEST(ServeCli, ASignalEndsTheRunWithCompleteOutputs) {
  const auto dir = testing::MakeTempDir("serve_cli_signal");
  const auto out = dir / "run";
  BackgroundRun run({"run", "--input", "synth:indoor?seed=9&frames=5000&size=96x64", "--out", out.string(),
                     "--threads", "1"},
                    dir, "long");
  ASSERT_GT(run.pid, 0);
  ASSERT_TRUE(run.WaitFor("[scal3r run] 5/5000", 120)) << ReadFileToString(run.err);
  ASSERT_EQ(kill(run.pid, SIGTERM), 0);
  ASSERT_EQ(run.ExitCode(120), 0) << ReadFileToString(run.err);
  const std::string err = ReadFileToString(run.err);
  EXPECT_NE(err.find("interrupted: stopping after frame"), std::string::npos) << err;
  EXPECT_NE(ReadFileToString(run.out).find("interrupted: the outputs cover the"), std::string::npos);
  const nlohmann::json report = nlohmann::json::parse(ReadFileToString(out / "run.json"));
  EXPECT_TRUE(report["summary"]["interrupted"].get<bool>());
  const int frames = report["summary"]["frames"].get<int>();
  EXPECT_GE(frames, 5);
  EXPECT_LT(frames, 5000);
  const Trajectory t = ReadTumTrajectory(out / "trajectory.tum");
  EXPECT_EQ(t.size(), static_cast<size_t>(frames));
  EXPECT_EQ(nlohmann::json::parse(ReadFileToString(out / "cameras.json"))["frames"].size(),
            static_cast<size_t>(frames));
  const std::string ply = ReadFileToString(out / "points.ply");
  const size_t body = ply.find("end_header\n") + 11;
  EXPECT_EQ(ply.size() - body, std::stoul(ply.substr(ply.find("element vertex ") + 15)) * 27);
}

}  // namespace
}  // namespace scal3r
