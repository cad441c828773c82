// The benchmarks run and report what they promise (a smoke test of `scal3r bench forward
// --backbone stream3r` and `scal3r bench train` on their tiny configurations; no timing is judged).
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

TEST(BenchCli, ForwardStream3rTiny) {
  const auto dir = testing::MakeTempDir("bench_cli");
  const testing::CliResult r = testing::RunScal3r(
      {"bench", "forward", "--backbone", "stream3r", "--configs", "tiny", "--frames", "3", "--threads", "2",
       "--json", (dir / "f.json").string()},
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(dir / "f.json"));
  EXPECT_EQ(j["backbone"], "stream3r");
  const auto& c = j["configs"]["tiny"];
  EXPECT_EQ(c["frames_timed"].get<int>(), 2);
  EXPECT_GT(c["frame_ms"].get<double>(), 0.0);
  EXPECT_GT(c["kv_cache_mib_after_last_frame"].get<double>(), 0.0);
  EXPECT_GT(j["sgemm_gflops"].get<double>(), 0.0);
  const testing::CliResult bad = testing::RunScal3r({"bench", "forward", "--backbone", "stream3r", "--configs", "huge"}, dir);
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("huge"), std::string::npos) << bad.err;
  std::filesystem::remove_all(dir);
}

TEST(BenchCli, TrainTiny) {
  const auto dir = testing::MakeTempDir("bench_cli");
  const testing::CliResult r = testing::RunScal3r(
      {"bench", "train", "--configs", "tiny", "--steps", "2", "--batch", "2", "--threads", "2", "--json",
       (dir / "t.json").string()},
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(dir / "t.json"));
  const auto& c = j["configs"]["tiny"];
  EXPECT_EQ(c["batch"].get<int>(), 2);
  EXPECT_EQ(c["trainable"].get<int64_t>(), 8025);  // the tiny model's token, projection and head
  EXPECT_GT(c["samples_per_s"].get<double>(), 0.0);
  EXPECT_GT(c["step_over_inference"].get<double>(), 0.0);
  EXPECT_GT(c["peak_rss_mib"].get<double>(), 0.0);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace scal3r
