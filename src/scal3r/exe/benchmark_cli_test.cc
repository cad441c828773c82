// `scal3r benchmark` end to end on mini-datasets written in each real layout, with the tiny fixture
// model ($SCAL3R_CUT3R_FIXTURE, default ../shared/fixtures/cut3r_tiny): every dataset reader through
// the command, shards merged = one unsharded run (results.json byte for byte), resume after kill -9,
// and bad input (exit 2, named, finished results kept).
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/io/benchmark_datasets_testing.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

class BenchmarkCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::MakeTempDir("benchmark_cli");
    weights_ = testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny") / "model.pth";
  }
  // The benchmark command with the tiny model at 224 and one thread (runs are reproducible).
  std::vector<std::string> Args(const std::string& dataset, const fs::path& root, const fs::path& out,
                                std::vector<std::string> extra = {}) const {
    std::vector<std::string> a = {"benchmark", "--dataset", dataset, "--root", root.string(), "--weights",
                                  weights_.string(), "--out", out.string(), "--size", "224", "--threads", "1"};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  }
  fs::path dir_, weights_;
};

Json ReadJson(const fs::path& p) { return Json::parse(ReadFileToString(p)); }

void ExpectFiniteRow(const Json& results, const std::string& sequence, const std::string& variant, int frames) {
  for (const Json& row : results["sequences"]) {
    if (row["name"] != sequence) continue;
    ASSERT_TRUE(row.contains(variant)) << sequence;
    EXPECT_EQ(row[variant]["frames"].get<int>(), frames) << sequence;
    for (const std::string k : {"ate", "rpe_trans", "rpe_rot_deg"}) {
      const double v = row[variant][k].get<double>();
      EXPECT_TRUE(std::isfinite(v) && v >= 0.0) << sequence << " " << k << " " << v;
    }
    return;
  }
  ADD_FAILURE() << "no row for " << sequence;
}

// Two processes (c10d on loopback) take the (sequence, variant) items from rank 0's store: rank 1
// runs in a folder of its own (as on another node), rank 0 gathers every item's metrics, and the
// results equal one process's, byte for byte.
TEST_F(BenchmarkCli, TwoProcessesShareTheSequencesAndEqualOneRun) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const fs::path root = dir_ / "kitti";
  const std::vector<std::pair<std::string, int>> sequences = {{"00", 6}, {"01", 3}, {"02", 5}, {"03", 4}, {"04", 3}};
  for (size_t i = 0; i < sequences.size(); ++i) {
    testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, sequences[i].first, sequences[i].second, static_cast<int>(i));
  }
  const std::vector<std::string> variants = {"--variant", "scal3r,chain"};
  testing::CliResult r = testing::RunScal3r(Args("kitti", root, dir_ / "one", variants), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const int port = testing::FreeLoopbackPort();
  std::vector<pid_t> pids;
  for (int rank = 0; rank < 2; ++rank) {
    std::vector<std::string> a = Args("kitti", root, dir_ / (rank == 0 ? "group" : "rank1"), variants);
    a.insert(a.end(), {"--dist-timeout", "120"});
    pids.push_back(testing::SpawnScal3r(a, {"RANK=" + std::to_string(rank), "WORLD_SIZE=2",
                                            "MASTER_PORT=" + std::to_string(port)},
                                        dir_, "rank" + std::to_string(rank)));
  }
  for (pid_t pid : pids) EXPECT_EQ(testing::WaitForExit(pid, 600.0), 0) << ReadFileToString(dir_ / "rank0.err")
                                                                         << ReadFileToString(dir_ / "rank1.err");
  EXPECT_EQ(ReadFileToString(dir_ / "group" / "results.json"), ReadFileToString(dir_ / "one" / "results.json"));
  int by_rank1 = 0;
  for (const auto& [name, frames] : sequences) {
    for (const std::string v : {"scal3r", "chain"}) {
      EXPECT_TRUE(fs::is_regular_file(dir_ / "group" / "sequences" / name / v / "metrics.json")) << name << " " << v;
      by_rank1 += fs::is_regular_file(dir_ / "rank1" / "sequences" / name / v / "metrics.json") ? 1 : 0;
    }
  }
  EXPECT_GE(by_rank1, 1) << "rank 1 ran nothing";
  EXPECT_FALSE(fs::exists(dir_ / "rank1" / "results.json"));
  EXPECT_NE(ReadFileToString(dir_ / "rank1.out").find("rank 1 of 2:"), std::string::npos);
  // --shard and a group: refused.
  r = testing::RunScal3r({"benchmark", "--dataset", "kitti", "--root", root.string(), "--weights", weights_.string(),
                          "--out", (dir_ / "both").string(), "--shard", "0/2", "--world-size", "2"},
                         dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--shard and a multi-process run"), std::string::npos) << r.err;
}

TEST_F(BenchmarkCli, KittiShardsMergeAndResumeEqualOneRun) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const fs::path root = dir_ / "kitti";
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "00", 5, 0);
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "03", 4, 1);
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "05", 5, 2);
  const std::vector<std::string> variants = {"--variant", "scal3r,chain,global-anchor"};

  const fs::path whole = dir_ / "whole";
  testing::CliResult r = testing::RunScal3r(Args("kitti", root, whole, variants), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string results = ReadFileToString(whole / "results.json");
  const Json j = Json::parse(results);
  EXPECT_EQ(j["dataset"], "kitti");
  EXPECT_TRUE(j["complete"].get<bool>());
  ASSERT_EQ(j["sequences"].size(), 3u);
  for (const std::string v : {"scal3r", "chain", "global-anchor"}) {
    ExpectFiniteRow(j, "00", v, 5);
    ExpectFiniteRow(j, "03", v, 4);
    // The average row is the arithmetic mean of the sequences.
    double sum = 0.0;
    for (const Json& row : j["sequences"]) sum += row[v]["ate"].get<double>();
    EXPECT_NEAR(j["average"][v]["ate"].get<double>(), sum / 3.0, 1e-12) << v;
  }
  // The variants are different estimates of the same frames.
  EXPECT_NE(j["sequences"][0]["scal3r"]["ate"], j["sequences"][0]["global-anchor"]["ate"]);
  // The per-sequence folder is a run folder plus metrics.json; the table names every sequence.
  EXPECT_TRUE(fs::is_regular_file(whole / "sequences" / "05" / "chain" / "trajectory.tum"));
  EXPECT_TRUE(fs::is_regular_file(whole / "sequences" / "05" / "chain" / "run.json"));
  const Json m = ReadJson(whole / "sequences" / "00" / "scal3r" / "metrics.json");
  EXPECT_EQ(m["poses_evaluated"].get<int>(), 5);
  EXPECT_GT(m["fps"].get<double>(), 0.0);
  const std::string md = ReadFileToString(whole / "results.md");
  EXPECT_NE(md.find("| 03 |"), std::string::npos);
  EXPECT_NE(md.find("**average**"), std::string::npos);
  EXPECT_NE(ReadFileToString(whole / "results.csv").find("average,chain,"), std::string::npos);
  EXPECT_NE(r.out.find("scal3r benchmark: 3 sequences (9 runs, 0 done before)"), std::string::npos) << r.out;

  // Two shards (every second sequence), merged: the same results.json, byte for byte.
  for (const std::string shard : {"0/2", "1/2"}) {
    r = testing::RunScal3r(Args("kitti", root, dir_ / ("shard" + shard.substr(0, 1)), {"--variant",
                                "scal3r,chain,global-anchor", "--shard", shard}), dir_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  EXPECT_EQ(ReadJson(dir_ / "shard0" / "benchmark.json")["sequences"], Json::parse(R"(["00", "05"])"));
  EXPECT_FALSE(ReadJson(dir_ / "shard1" / "results.json")["complete"].get<bool>());
  r = testing::RunScal3r({"benchmark", "merge", (dir_ / "shard0").string(), (dir_ / "shard1").string(), "--out",
                          (dir_ / "merged").string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReadFileToString(dir_ / "merged" / "results.json"), results);
  // A shard given twice: a sequence in two shards.
  r = testing::RunScal3r({"benchmark", "merge", (dir_ / "shard0").string(), (dir_ / "shard0").string(), "--out",
                          (dir_ / "merged2").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("is in two shards"), std::string::npos) << r.err;

  // kill -9 after the first sequence finished, then --resume: the same results, finished runs kept.
  const fs::path killed = dir_ / "killed";
  const std::vector<std::string> args = Args("kitti", root, killed, variants);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    std::vector<char*> argv = {const_cast<char*>(SCAL3R_BINARY)};
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    freopen("/dev/null", "w", stdout);
    freopen("/dev/null", "w", stderr);
    execv(SCAL3R_BINARY, argv.data());
    _exit(127);
  }
  const fs::path first = killed / "sequences" / "00" / "global-anchor" / "metrics.json";
  const auto start = std::chrono::steady_clock::now();
  while (!fs::exists(first) && std::chrono::steady_clock::now() - start < std::chrono::seconds(300)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(fs::exists(first)) << "the first sequence did not finish";
  ASSERT_FALSE(fs::exists(killed / "sequences" / "05" / "global-anchor" / "metrics.json")) << "killed too late";
  const std::string first_metrics = ReadFileToString(first);
  // Without --resume the folder is refused (nothing finished is overwritten).
  r = testing::RunScal3r(Args("kitti", root, killed, variants), dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("already holds a benchmark"), std::string::npos) << r.err;
  // --resume with other settings is refused, naming what differs.
  std::vector<std::string> other = Args("kitti", root, killed, {"--variant", "chain", "--resume"});
  r = testing::RunScal3r(other, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("variants differs"), std::string::npos) << r.err;
  std::vector<std::string> resume = args;
  resume.push_back("--resume");
  r = testing::RunScal3r(resume, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("done before"), std::string::npos);
  EXPECT_EQ(ReadFileToString(first), first_metrics);
  EXPECT_EQ(ReadFileToString(killed / "results.json"), results);
}

TEST_F(BenchmarkCli, KittiLoopClosurePerSequence) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const fs::path salad = testing::DataDir("SCAL3R_SALAD_FIXTURE", "fixtures/salad_tiny");
  SCAL3R_SKIP_IF_MISSING(salad);
  const fs::path root = dir_ / "kitti";
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "08", 4);
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "03", 4);
  const fs::path out = dir_ / "loops";
  const testing::CliResult r = testing::RunScal3r(
      Args("kitti", root, out, {"--variant", "scal3r,chain", "--loop-weights", (salad / "dino_salad.ckpt").string(),
                                "--loop-backbone", (salad / "backbone.pth").string()}),
      dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // 08: the reference's threshold 0.45 and gap 500, in the metrics and in the run's options.
  const Json m08 = ReadJson(out / "sequences" / "08" / "scal3r" / "metrics.json");
  EXPECT_TRUE(m08["loop_closure"].get<bool>());
  EXPECT_DOUBLE_EQ(m08["loop_settings"]["threshold"].get<double>(), 0.45);
  EXPECT_EQ(m08["loop_settings"]["gap"].get<int>(), 500);
  const Json run08 = ReadJson(out / "sequences" / "08" / "scal3r" / "run.json")["options"];
  EXPECT_TRUE(run08["loop_closure"].get<bool>());
  EXPECT_EQ(run08["loop_gap"].get<int>(), 500);
  // 03 runs without loop closure, and so does every chain.
  EXPECT_FALSE(ReadJson(out / "sequences" / "03" / "scal3r" / "metrics.json")["loop_closure"].get<bool>());
  EXPECT_FALSE(ReadJson(out / "sequences" / "03" / "scal3r" / "run.json")["options"]["loop_closure"].get<bool>());
  EXPECT_FALSE(ReadJson(out / "sequences" / "08" / "chain" / "run.json")["options"]["loop_closure"].get<bool>());
  // A sequence given twice.
  const testing::CliResult twice = testing::RunScal3r(Args("kitti", root, dir_ / "twice", {"--sequences", "03,03"}), dir_);
  EXPECT_EQ(twice.exit_code, 2);
  EXPECT_NE(twice.err.find("sequence '03' given twice"), std::string::npos) << twice.err;
}

TEST_F(BenchmarkCli, EveryDatasetLayout) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  struct Case {
    BenchmarkDataset dataset;
    std::string name, sequence;
    int frames;     // written
    int expected;   // scored
  };
  const std::vector<Case> cases = {
      {BenchmarkDataset::kVkitti, "vkitti", "Scene01", 4, 4},
      {BenchmarkDataset::kSintel, "sintel", "alley_2", 4, 4},
      {BenchmarkDataset::kTum, "tum", "rgbd_dataset_freiburg3_sitting_static", 4, 4},
      {BenchmarkDataset::kScannet, "scannet", "scene0707_00", 5, 4},  // one pose is -inf
      {BenchmarkDataset::kSevenScenes, "7scenes", "chess/seq-03", 3, 3},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const fs::path root = dir_ / c.name;
    testing::WriteMiniSequence(c.dataset, root, c.sequence, c.frames);
    const fs::path out = dir_ / (c.name + "_out");
    // Sintel with --report: each run's report against its ground truth, linked from results.md.
    const bool report = c.dataset == BenchmarkDataset::kSintel;
    const testing::CliResult r =
        testing::RunScal3r(Args(c.name, root, out, report ? std::vector<std::string>{"--report"} : std::vector<std::string>{}), dir_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    if (report) {
      const fs::path run = out / "sequences" / c.sequence / "scal3r";
      EXPECT_TRUE(fs::is_regular_file(run / "report.html"));
      EXPECT_EQ(ReadTumTrajectory(run / "groundtruth.tum").size(), static_cast<size_t>(c.expected));
      EXPECT_NE(ReadFileToString(out / "results.md").find("[alley_2](sequences/alley_2/scal3r/report.html)"),
                std::string::npos);
    }
    const Json j = ReadJson(out / "results.json");
    ExpectFiniteRow(j, c.sequence, "scal3r", c.expected);
    const Json run = ReadJson(out / "sequences" / c.sequence / "scal3r" / "run.json");
    EXPECT_EQ(run["summary"]["frames"].get<int>(), c.expected);
    if (c.dataset == BenchmarkDataset::kSevenScenes) {
      const Json m = ReadJson(out / "sequences" / c.sequence / "scal3r" / "metrics.json");
      for (const std::string k : {"accuracy_mean", "accuracy_median", "completeness_mean", "completeness_median"}) {
        EXPECT_TRUE(std::isfinite(m[k].get<double>()) && m[k].get<double>() >= 0.0) << k;
      }
      EXPECT_GE(m["nc_mean"].get<double>(), 0.0);
      EXPECT_LE(m["nc_mean"].get<double>(), 1.0);
      EXPECT_GT(m["points"].get<int>(), 1000);
      EXPECT_NE(ReadFileToString(out / "results.md").find("scal3r Acc"), std::string::npos);
    }
  }
}

TEST_F(BenchmarkCli, BadInputIsNamedAndKeepsFinishedResults) {
  SCAL3R_SKIP_IF_MISSING(weights_);
  const fs::path root = dir_ / "kitti";
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "00", 4);
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "01", 4);
  testing::CliResult r = testing::RunScal3r(Args("kitti", dir_ / "nope", dir_ / "o1"), dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("nope: dataset root not found"), std::string::npos) << r.err;
  r = testing::RunScal3r(Args("kitti", root, dir_ / "o1", {"--sequences", "00,07"}), dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("no kitti sequence '07' (found: 00, 01)"), std::string::npos) << r.err;
  r = testing::RunScal3r(Args("kitti", root, dir_ / "o1", {"--shard", "2/2"}), dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--shard"), std::string::npos) << r.err;

  // A finished benchmark of 00; then 01 loses its ground truth: a run over both fails before it
  // runs anything and names the file; the finished benchmark's folder is refused, not overwritten.
  const fs::path out = dir_ / "out";
  r = testing::RunScal3r(Args("kitti", root, out, {"--sequences", "00"}), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string results = ReadFileToString(out / "results.json");
  fs::remove(root / "poses" / "01.txt");
  r = testing::RunScal3r(Args("kitti", root, out, {"--sequences", "00"}), dir_);
  EXPECT_EQ(r.exit_code, 2);  // the folder holds a benchmark
  r = testing::RunScal3r(Args("kitti", root, dir_ / "out2"), dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("poses/01.txt: KITTI ground truth (poses/01.txt) not found"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "out2" / "sequences"));
  // A frame / pose count mismatch.
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "01", 4);
  const std::string poses = ReadFileToString(root / "poses" / "01.txt");
  WriteFileAtomically(root / "poses" / "01.txt", poses + poses.substr(0, poses.find('\n') + 1));
  r = testing::RunScal3r(Args("kitti", root, dir_ / "out3"), dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("01.txt: 5 ground-truth poses for 4 frames"), std::string::npos) << r.err;
  // An unreadable frame in the second sequence: 00 finished and its results stay.
  WriteFileAtomically(root / "poses" / "01.txt", poses);
  WriteFileAtomically(root / "sequences" / "01" / "image_2" / "000002.png", "not a png");
  r = testing::RunScal3r(Args("kitti", root, dir_ / "out4"), dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("000002.png"), std::string::npos) << r.err;
  const Json partial = ReadJson(dir_ / "out4" / "results.json");
  ASSERT_EQ(partial["sequences"].size(), 1u);
  EXPECT_EQ(partial["sequences"][0]["name"], "00");
  EXPECT_FALSE(partial["complete"].get<bool>());
  EXPECT_EQ(ReadFileToString(out / "results.json"), results);

  // A non-finite figure (JSON null) is shown, kept out of the mean and counted, not fatal.
  Json m = ReadJson(out / "sequences" / "00" / "scal3r" / "metrics.json");
  m["ate"] = nullptr;
  WriteFileAtomically(out / "sequences" / "00" / "scal3r" / "metrics.json", m.dump(2));
  r = testing::RunScal3r({"benchmark", "merge", out.string(), "--out", (dir_ / "nan").string()}, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Json nan = ReadJson(dir_ / "nan" / "results.json");
  EXPECT_TRUE(nan["sequences"][0]["scal3r"]["ate"].is_null());
  EXPECT_TRUE(nan["average"]["scal3r"]["ate"].is_null());
  EXPECT_EQ(nan["average"]["scal3r"]["non_finite"].get<int>(), 1);
  EXPECT_TRUE(nan["average"]["scal3r"]["rpe_trans"].is_number());
  // Merging into a folder that holds a benchmark is refused.
  r = testing::RunScal3r({"benchmark", "merge", out.string(), "--out", (dir_ / "nan").string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("already holds a benchmark"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace scal3r
