// Runs the scal3r binary as a user would. The evo cases come from $SCAL3R_TRAJECTORY_DATA
// (default ../shared/data/trajectories)/expected.json; every flag is derived from the case.
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

class EvalCliTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::MakeTempDir("eval_cli"); }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  testing::CliResult Run(const std::vector<std::string>& args) {
    return testing::RunScal3r(args, dir_);
  }

  std::filesystem::path Write(const std::string& name, const std::string& content) {
    const auto path = dir_ / name;
    std::ofstream(path) << content;
    return path;
  }

  std::filesystem::path dir_;
};

std::filesystem::path DataFolder() {
  return testing::DataDir("SCAL3R_TRAJECTORY_DATA", "data/trajectories");
}

TEST_F(EvalCliTest, ReproducesEveryEvoCase) {
  const auto folder = DataFolder();
  SCAL3R_SKIP_IF_MISSING(folder / "expected.json");
  std::ifstream in(folder / "expected.json");
  const nlohmann::json expected = nlohmann::json::parse(in);
  ASSERT_FALSE(expected.at("cases").empty());
  for (const auto& [name, c] : expected.at("cases").items()) {
    SCOPED_TRACE(name);
    const std::string metric = c.at("metric").get<std::string>();
    const auto json_path = dir_ / (name + ".json");
    std::vector<std::string> args = {"eval",
                                     metric == "ape" ? "ate" : "rpe",
                                     "--gt",
                                     (folder / c.at("reference").get<std::string>()).string(),
                                     "--est",
                                     (folder / c.at("estimate").get<std::string>()).string(),
                                     "--format",
                                     c.at("format").get<std::string>(),
                                     "--align",
                                     c.at("alignment").get<std::string>(),
                                     "--json",
                                     json_path.string()};
    if (c.at("pose_relation").get<std::string>() == "angle_deg") args.push_back("--rotation");
    if (c.contains("association")) {
      args.push_back("--t-max-diff");
      args.push_back(std::to_string(c["association"]["t_max_diff_s"].get<double>()));
    }
    if (metric == "rpe") {
      const std::string unit = c.at("delta_unit").get<std::string>();
      args.push_back("--delta");
      args.push_back(nlohmann::json(c.at("delta")).dump());
      args.push_back("--delta-unit");
      args.push_back(unit == "meters" ? "m" : unit);
      if (c.value("all_pairs", false)) args.push_back("--all-pairs");
    }
    const testing::CliResult r = Run(args);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("rmse"), std::string::npos) << r.out;
    const nlohmann::json got = nlohmann::json::parse(ReadFileToString(json_path));
    for (const char* key : {"rmse", "mean", "median", "std", "min", "max", "sse"}) {
      const double e = c.at("stats").at(key).get<double>();
      EXPECT_NEAR(got.at(key).get<double>(), e, 1e-9 * std::abs(e)) << key;
    }
    EXPECT_EQ(got.at("pairs").get<size_t>(), c.at("num_pairs").get<size_t>());
    const double scale =
        c.contains("alignment_result") ? c["alignment_result"]["scale"].get<double>() : 1.0;
    EXPECT_NEAR(got.at("scale").get<double>(), scale, 1e-9 * scale);
  }
}

TEST_F(EvalCliTest, MalformedFileIsOneLineErrorWithFileAndLine) {
  const std::string good = "1 0 0 0 0 1 0 0 0 0 1 0\n";
  const auto gt = Write("gt.txt", good + good + good);
  const auto bad = Write("bad.txt", good + good + "1 0 0 0 0 1 0 0 0 0 1\n");
  const testing::CliResult r =
      Run({"eval", "ate", "--gt", gt.string(), "--est", bad.string(), "--format", "kitti"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find(bad.string() + ":3:"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_TRUE(r.out.empty()) << r.out;
}

TEST_F(EvalCliTest, MissingFileNamesIt) {
  const auto gt = Write("gt.txt", "1 0 0 0 0 0 0 1\n");
  const testing::CliResult r = Run({"eval", "ate", "--gt", gt.string(), "--est",
                           (dir_ / "nope.txt").string(), "--format", "tum"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("nope.txt"), std::string::npos) << r.err;
}

TEST_F(EvalCliTest, UsageErrorsExitTwo) {
  const auto gt = Write("gt.txt", "1 0 0 0 0 0 0 1\n");
  EXPECT_EQ(Run({"eval", "ate", "--gt", gt.string()}).exit_code, 2);  // --est missing
  EXPECT_EQ(Run({"eval", "ate", "--gt", gt.string(), "--est", gt.string(), "--align", "sim2"})
                .exit_code,
            2);
  EXPECT_EQ(Run({"eval", "rpe", "--gt", gt.string(), "--est", gt.string(), "--delta", "-1"})
                .exit_code,
            2);
  EXPECT_EQ(Run({"eval", "rpe", "--gt", gt.string(), "--est", gt.string(), "--delta", "1.5"})
                .exit_code,
            2);
  EXPECT_EQ(Run({"eval"}).exit_code, 2);
  EXPECT_EQ(Run({"nonsense"}).exit_code, 2);
  EXPECT_EQ(Run({}).exit_code, 2);
  EXPECT_EQ(Run({"--help"}).exit_code, 0);
  EXPECT_EQ(Run({"eval", "ate", "--help"}).exit_code, 0);
}

TEST_F(EvalCliTest, FailedRunKeepsExistingJson) {
  const auto json = Write("result.json", "{\"keep\": true}\n");
  const auto gt = Write("gt.txt", "1 0 0 0 0 0 0 1\n");
  const auto est = Write("est.txt", "5 0 0 0 0 0 0 1\n");  // no matching stamps
  const testing::CliResult r = Run({"eval", "ate", "--gt", gt.string(), "--est", est.string(), "--format",
                           "tum", "--json", json.string()});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("no matching timestamps"), std::string::npos) << r.err;
  EXPECT_EQ(ReadFileToString(json), "{\"keep\": true}\n");
}

TEST_F(EvalCliTest, SmallTumExampleEndToEnd) {
  // A square walked twice as large and shifted: Sim(3) alignment removes it exactly.
  const auto gt = Write("gt.tum",
                        "0.0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n"
                        "0.2 1 1 0 0 0 0 1\n0.3 0 1 0.5 0 0 0 1\n");
  const auto est = Write("est.tum",
                         "0.001 10 0 0 0 0 0 1\n0.101 12 0 0 0 0 0 1\n"
                         "0.201 12 2 0 0 0 0 1\n0.301 10 2 1 0 0 0 1\n");
  const auto json = dir_ / "out.json";
  const testing::CliResult r = Run({"eval", "ate", "--gt", gt.string(), "--est", est.string(), "--format",
                           "tum", "--align", "sim3", "--json", json.string()});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json got = nlohmann::json::parse(ReadFileToString(json));
  EXPECT_EQ(got.at("pairs").get<int>(), 4);
  EXPECT_NEAR(got.at("scale").get<double>(), 0.5, 1e-12);
  EXPECT_LT(got.at("rmse").get<double>(), 1e-12);
  EXPECT_NE(r.out.find("associated 4 of 4"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace scal3r
