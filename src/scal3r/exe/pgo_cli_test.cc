// `scal3r pgo` on the shipped graphs ($SCAL3R_POSEGRAPH_DATA, default ../shared/data/posegraphs)
// and on malformed input.
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

class PgoCliTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::MakeTempDir("pgo_cli"); }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path Write(const std::string& name, const std::string& content) {
    std::ofstream(dir_ / name) << content;
    return dir_ / name;
  }
  std::filesystem::path dir_;
};

TEST_F(PgoCliTest, ReproducesTheCeresOptimumOfSmallGrid) {
  const auto data = testing::DataDir("SCAL3R_POSEGRAPH_DATA", "data/posegraphs");
  SCAL3R_SKIP_IF_MISSING(data / "expected.json");
  std::ifstream in(data / "expected.json");
  const nlohmann::json expected = nlohmann::json::parse(in);
  const auto& g = expected.at("graphs").at("smallGrid3D");
  const auto json = dir_ / "out.json";
  const auto out = dir_ / "out.g2o";
  const testing::CliResult r = testing::RunScal3r(
      {"pgo", "--g2o", (data / g.at("file").get<std::string>()).string(), "--json", json.string(),
       "--out", out.string()},
      dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json got = nlohmann::json::parse(ReadFileToString(json));
  for (const char* key : {"initial_cost", "final_cost", "iterations", "seconds", "converged"}) {
    EXPECT_TRUE(got.contains(key)) << key;
  }
  const double initial = g.at("initial_cost").at("correct_weighting").get<double>();
  const double optimum = g.at("ceres_correct_weighting").at("final_cost").get<double>();
  EXPECT_NEAR(got["initial_cost"].get<double>(), initial, 1e-9 * initial);
  EXPECT_NEAR(got["final_cost"].get<double>(), optimum, 1e-4 * optimum);
  EXPECT_TRUE(got["converged"].get<bool>());
  // The optimised graph starts at the optimum.
  const testing::CliResult again = testing::RunScal3r({"pgo", "--g2o", out.string(), "--json", json.string()}, dir_);
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_NEAR(nlohmann::json::parse(ReadFileToString(json))["initial_cost"].get<double>(), optimum,
              1e-4 * optimum);
}

TEST_F(PgoCliTest, BadInputExitsTwoNamingTheLine) {
  const std::string v0 = "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n", v1 = "VERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\n";
  std::string info;
  for (int r = 0; r < 6; ++r) {
    for (int c = r; c < 6; ++c) info += r == c ? " 1" : " 0";
  }
  const auto bad = Write("bad.g2o", v0 + v1 + "EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 1 0\n");
  testing::CliResult r = testing::RunScal3r({"pgo", "--g2o", bad.string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("bad.g2o:3"), std::string::npos) << r.err;
  const auto unknown = Write("unknown.g2o", v0 + "EDGE_SE3:QUAT 0 7 1 0 0 0 0 0 1" + info + "\n");
  r = testing::RunScal3r({"pgo", "--g2o", unknown.string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("unknown.g2o:2"), std::string::npos) << r.err;
  const std::string negative = " -1" + info.substr(2);  // I11 = -1
  const auto npd = Write("npd.g2o", v0 + v1 + "EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1" + negative + "\n");
  r = testing::RunScal3r({"pgo", "--g2o", npd.string()}, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("not positive definite (lines 3)"), std::string::npos) << r.err;
  EXPECT_EQ(testing::RunScal3r({"pgo"}, dir_).exit_code, 2);
}

}  // namespace
}  // namespace scal3r
