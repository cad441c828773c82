// The benchmarks run and report what they promise (a smoke test of `scal3r bench forward` on CUT3R's
// and STream3R's tiny configurations and `scal3r bench train` on their tiny configurations, and of `scal3r
// bench pgo`'s paced passes and smoother yardstick on a short KITTI stream; no timing is judged).
#include <cmath>
#include <cstdlib>
#include <string>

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
  EXPECT_EQ(c["frames_timed"].get<int>(), 3);  // after one warm-up frame
  EXPECT_GT(c["frame_ms"].get<double>(), 0.0);
  EXPECT_GT(c["kv_cache_mib_after_last_frame"].get<double>(), 0.0);
  EXPECT_GT(j["sgemm_gflops"].get<double>(), 0.0);
  const testing::CliResult bad = testing::RunScal3r({"bench", "forward", "--backbone", "stream3r", "--configs", "huge"}, dir);
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("huge"), std::string::npos) << bad.err;
  std::filesystem::remove_all(dir);
}

// CUT3R's tiny configuration as a run drives it (warm-up, references, state written back), in fp32 and
// bf16 on 1 and 2 threads, with the FLOPs per stage and the untuned baseline in a child process.
TEST(BenchCli, ForwardCut3rTinyStagesThreadsAndUntunedBaseline) {
  const auto dir = testing::MakeTempDir("bench_cli_forward");
  const testing::CliResult r = testing::RunScal3r(
      {"bench", "forward", "--configs", "tiny", "--frames", "3", "--warmup", "1", "--threads", "1,2", "--precision",
       "fp32,bf16", "--baseline", "untuned", "--json", (dir / "f.json").string()},
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(dir / "f.json"));
  EXPECT_TRUE(j["tuning"]["enabled"].get<bool>());
  EXPECT_FALSE(j["untuned_baseline_tuning"]["enabled"].get<bool>());
  // The child does not inherit what the tuning added to this process's environment.
  if (j["tuning"]["omp_wait_policy_set_by_scal3r"].get<bool>()) {
    EXPECT_EQ(j["untuned_baseline_tuning"]["omp_wait_policy"], "");
  }
  for (const char* threads : {"1", "2"}) {
    const auto& c = j["by_threads"][threads]["configs"]["tiny"];
    EXPECT_EQ(j["by_threads"][threads]["threads"].get<int>(), std::stoi(threads));
    for (const char* precision : {"fp32", "bf16"}) {
      SCOPED_TRACE(std::string(threads) + " threads, " + precision);
      const auto& e = c["precision"][precision];
      EXPECT_EQ(e["frames_timed"].get<int>(), 3);
      EXPECT_EQ(e["references"], nlohmann::json::array({1, 2, 3}));  // the warm-up frame had none
      // The tiny encoder, counted by hand: a 16x16 patch embedding of 3 -> 32 channels on 4 x 6 patches
      // (2 * 24 * 32 * 768), then 2 blocks of width 32 over 24 tokens: qkv (2 * 24 * 32 * 96), scores
      // and values (2 x 2 * 24 * 24 * 32), projection (2 * 24 * 32 * 32), MLP (2 x 2 * 24 * 32 * 128).
      const double encoder = 2.0 * 24 * 32 * 768 +
                             2 * (2.0 * 24 * 32 * 96 + 2 * 2.0 * 24 * 24 * 32 + 2.0 * 24 * 32 * 32 + 2 * 2.0 * 24 * 32 * 128);
      EXPECT_DOUBLE_EQ(e["stages"]["encoder"]["gflop"].get<double>() * 1e9, encoder);
      EXPECT_GT(e["stages"]["decoder"]["gflop"].get<double>(), 0.0);
      EXPECT_GT(e["stages"]["heads"]["gflop"].get<double>(), 0.0);
      EXPECT_GT(e["stages"]["encoder"]["gflops"].get<double>(), 0.0);
      const auto& base = j["untuned_baseline"][threads]["tiny"][precision];
      EXPECT_GT(base["untuned_frame_s"].get<double>(), 0.0);
      EXPECT_EQ(base["tuned_frame_s"], e["frame_s"]);  // the ratio is against this run's own row
    }
  }
  // The first thread count is also the top level (the layout without a thread list).
  EXPECT_EQ(j["threads"].get<int>(), 1);
  EXPECT_EQ(j["configs"]["tiny"]["precision"]["fp32"]["frame_s"], j["by_threads"]["1"]["configs"]["tiny"]["precision"]["fp32"]["frame_s"]);
  const testing::CliResult bad = testing::RunScal3r({"bench", "forward", "--configs", "tiny", "--threads", "1,x"}, dir);
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("'x'"), std::string::npos) << bad.err;
  std::filesystem::remove_all(dir);
}

// A short KITTI 00 stream (../shared/data/trajectories or $SCAL3R_TRAJECTORY_DATA): the unpaced
// pass, one pass paced by the wall clock, the exact-incremental smoother yardstick.
TEST(BenchCli, PgoPacedWithSmootherYardstick) {
  const auto gt = testing::DataDir("SCAL3R_TRAJECTORY_DATA", "data/trajectories") / "KITTI_00_gt.txt";
  SCAL3R_SKIP_IF_MISSING(gt);
  const auto dir = testing::MakeTempDir("bench_cli_pgo");
  const testing::CliResult r = testing::RunScal3r(
      {"bench", "pgo", "--gt", gt.string(), "--posegraphs", "", "--max-frames", "240", "--fps", "120",
       "--smoother-every", "40", "--json", (dir / "p.json").string()},
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(dir / "p.json"));
  const auto& s = j["stream"];
  EXPECT_EQ(s["fps"].get<double>(), 0.0);
  // 240 frames plus an overlap view after every 10th.
  EXPECT_EQ(s["frames"].get<int>(), 240 + 24);
  ASSERT_EQ(j["paced"].size(), 1u);
  const auto& p = j["paced"][0];
  EXPECT_EQ(p["fps"].get<double>(), 120.0);
  EXPECT_EQ(p["frames"], s["frames"]);
  // Paced, the stream takes at least its duration by the wall clock.
  EXPECT_GE(p["stream_s"].get<double>(), (264 - 1) / 120.0);
  // Frames 40, 80, ..., 200 (frame 0 is not sampled; 240 is past the stream).
  EXPECT_EQ(j["smoother"]["solves"].get<int>(), 5);
  for (const auto* pass : {&s, &p}) {
    EXPECT_EQ((*pass)["smoother_samples"].get<int>(), 5);
    const double ours = (*pass)["ate_online_at_samples_m"].get<double>();
    const double smoother = (*pass)["ate_smoother_at_samples_m"].get<double>();
    EXPECT_GT(smoother, 0.0);
    EXPECT_NEAR((*pass)["online_over_smoother"].get<double>(), ours / smoother, 1e-9);
    // The online estimates beat chaining, and the smoother, which sees the same factors solved to
    // convergence, is no worse than chaining either.
    EXPECT_LT((*pass)["ate_online_m"].get<double>(), (*pass)["ate_chain_m"].get<double>());
    EXPECT_LT(smoother, (*pass)["ate_chain_m"].get<double>());
  }
  // Finalize reaches the batch optimum; the breakdown adds up to at most the batch time.
  EXPECT_LT(std::abs(s["final_cost"].get<double>() - s["batch_cost"].get<double>()) / s["batch_cost"].get<double>(),
            1e-6);
  const auto& bd = s["batch_breakdown_s"];
  const double parts = bd["setup"].get<double>() + bd["linearize"].get<double>() + bd["factorize"].get<double>() +
                       bd["evaluate"].get<double>();
  EXPECT_GT(bd["factorize"].get<double>(), 0.0);
  EXPECT_LE(parts, s["batch_s"].get<double>() * 1.01);
  EXPECT_NE(r.out.find("120 fps"), std::string::npos) << r.out;
  // The stream's graph with Huber, solved by ours and by Ceres: the same optimum.
  const auto& c = j["stream_graph_vs_ceres"];
  EXPECT_GT(c["ours_iterations"].get<int>(), 0);
  EXPECT_GT(c["ceres_iterations"].get<int>(), 0);
  EXPECT_NEAR(c["ours_cost"].get<double>(), c["ceres_cost"].get<double>(), 1e-5 * c["ceres_cost"].get<double>());
  std::filesystem::remove_all(dir);
}

// The robustness curve on a short KITTI stream: each outlier rate without and with false loops,
// and with outlier rejection, which on this stretch leaves out the false loops and most outliers.
TEST(BenchCli, PgoRobustnessCurve) {
  const auto gt = testing::DataDir("SCAL3R_TRAJECTORY_DATA", "data/trajectories") / "KITTI_00_gt.txt";
  SCAL3R_SKIP_IF_MISSING(gt);
  const auto dir = testing::MakeTempDir("bench_cli_pgo");
  const testing::CliResult r = testing::RunScal3r(
      {"bench", "pgo", "--gt", gt.string(), "--posegraphs", "", "--no-ceres-stream", "--max-frames", "400",
       "--robustness", "0,0.1", "--false-loops", "2", "--reject-above", "1.345", "--json", (dir / "p.json").string()},
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(dir / "p.json"));
  const auto& rows = j["robustness"];
  ASSERT_EQ(rows.size(), 4u);
  for (size_t k = 0; k < 4; ++k) {
    const auto& row = rows[k];
    EXPECT_EQ(row["outlier_rate"].get<double>(), k < 2 ? 0.0 : 0.1);
    EXPECT_EQ(row["false_loops"].get<int>(), k % 2 == 0 ? 0 : 2);
    if (k < 2) EXPECT_EQ(row["outlier_edges"].get<int>(), 0);
    if (k >= 2) EXPECT_GT(row["outlier_edges"].get<int>(), 300);  // ~10 % of ~4,400 edges
    for (const char* key : {"ate_chain_m", "ate_online_m", "ate_final_m", "ate_final_rejection_m"}) {
      EXPECT_TRUE(std::isfinite(row[key].get<double>()) && row[key].get<double>() > 0.0) << key << " row " << k;
    }
  }
  // The clean stream: nothing to reject, the same result.
  EXPECT_EQ(rows[0]["rejected_factors"].get<int>(), 0);
  EXPECT_NEAR(rows[0]["ate_final_rejection_m"].get<double>(), rows[0]["ate_final_m"].get<double>(), 1e-6);
  // False loops bend the trajectory; rejection leaves them out.
  for (const size_t k : {1u, 3u}) {
    EXPECT_GT(rows[k]["ate_final_m"].get<double>(), 5.0 * rows[0]["ate_final_m"].get<double>()) << k;
    EXPECT_LT(rows[k]["ate_final_rejection_m"].get<double>(), 2.0 * rows[0]["ate_final_m"].get<double>()) << k;
  }
  EXPECT_GT(rows[2]["rejected_factors"].get<int>(), 300);
  EXPECT_LT(rows[2]["ate_final_rejection_m"].get<double>(), rows[2]["ate_final_m"].get<double>());
  EXPECT_NE(r.out.find("robustness"), std::string::npos) << r.out;
  std::filesystem::remove_all(dir);
}

// bench soak on a short rendered sequence (the embedded model): both memory modes, each in its own
// process, windows with RSS and backend latency, the runs' folders kept with --out; bad windows.
TEST(BenchCli, SoakBothModes) {
  const auto dir = testing::MakeTempDir("bench_cli");
  const testing::CliResult r = testing::RunScal3r(
      {"bench", "soak", "--frames", "40", "--window", "20", "--threads", "2", "--out", (dir / "runs").string(),
       "--json", (dir / "s.json").string()},
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(dir / "s.json"));
  for (const char* mode : {"bounded", "keep-all"}) {
    const auto& m = j["modes"][mode];
    ASSERT_EQ(m["windows"].size(), 2u) << mode;
    for (const auto& w : m["windows"]) {
      EXPECT_GT(w["rss_mib"].get<double>(), 0.0);
      EXPECT_GE(w["backend_p99_ms"].get<double>(), w["backend_median_ms"].get<double>());
      EXPECT_GT(w["backend_median_ms"].get<double>(), 0.0);
    }
    EXPECT_EQ(m["windows"][1]["frames"].get<int>(), 40);
    EXPECT_EQ(m["pose_graph_views"].get<int>(), 40);  // shorter than --pgo-full-views
    EXPECT_TRUE(std::filesystem::is_regular_file(dir / "runs" / mode / "trajectory.tum")) << mode;
  }
  EXPECT_EQ(j["windows"], j["modes"]["bounded"]["windows"]);
  EXPECT_GT(j["final_rss_ratio"].get<double>(), 0.0);
  const auto options = nlohmann::json::parse(ReadFileToString(dir / "runs" / "keep-all" / "run.json"))["options"];
  EXPECT_TRUE(options["keep_all_state"].get<bool>());
  const testing::CliResult bad = testing::RunScal3r({"bench", "soak", "--frames", "10", "--window", "20"}, dir);
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("--window at most --frames"), std::string::npos) << bad.err;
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

// --world-size 2: the same steps alone and by a group of two processes (c10d on loopback), in one call.
TEST(BenchCli, TrainTinyAloneAndAsAGroupOfTwo) {
  const auto dir = testing::MakeTempDir("bench_cli");
  const testing::CliResult r = testing::RunScal3r(
      {"bench", "train", "--configs", "tiny", "--steps", "3", "--batch", "2", "--threads", "1", "--world-size", "2",
       "--json", (dir / "t.json").string()},
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(dir / "t.json"));
  const auto& one = j["configs"]["tiny"]["1"];
  const auto& two = j["configs"]["tiny"]["2"];
  EXPECT_EQ(one["global_batch"].get<int>(), 2);
  EXPECT_EQ(two["global_batch"].get<int>(), 4);
  EXPECT_EQ(one["allreduce_ms_per_step"].get<double>(), 0.0);
  EXPECT_GT(two["allreduce_ms_per_step"].get<double>(), 0.0);
  EXPECT_GT(two["samples_per_s"].get<double>(), 0.0);
  EXPECT_NE(r.out.find("tiny                2       2            4"), std::string::npos) << r.out;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace scal3r
