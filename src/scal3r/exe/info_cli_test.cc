// The process tuning as the libraries see it (util/process_tuning.h), through `scal3r info`: what
// scal3r sets when the environment lacks it, what the user sets wins, SCAL3R_TUNING=off.
#include <cstdlib>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

struct Info {
  int exit_code = -1;
  nlohmann::json json;
  std::string err;
};

// `env -u <the tuning variables> <assignments> scal3r info --json`: the child starts from an
// environment without what this (tuned) test process inherited.
Info RunInfo(const std::string& assignments, const std::filesystem::path& dir) {
  const std::string out = (dir / "info.json").string(), err = (dir / "info.err").string();
  const std::string command = "env -u OMP_WAIT_POLICY -u OPENBLAS_CORETYPE -u SCAL3R_TUNED_ENV -u SCAL3R_TUNING " +
                              assignments + " " + testing::ShellQuote(SCAL3R_BINARY) + " info --json > " +
                              testing::ShellQuote(out) + " 2> " + testing::ShellQuote(err);
  const int status = std::system(command.c_str());
  Info info;
  info.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  info.err = ReadFileToString(err);
  if (info.exit_code == 0) info.json = nlohmann::json::parse(ReadFileToString(out));
  return info;
}

bool CpuHasAvx512() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("flags", 0) == 0) {
      const std::string f = line + " ";
      for (const char* flag : {" avx512f ", " avx512cd ", " avx512bw ", " avx512dq ", " avx512vl "}) {
        if (f.find(flag) == std::string::npos) return false;
      }
      return true;
    }
  }
  return false;
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

TEST(InfoCli, Scal3rSetsWhatTheEnvironmentLacksAndTheLibrariesReadIt) {
  const auto dir = testing::MakeTempDir("info_cli");
  // OMP_DISPLAY_ENV: libgomp prints the settings it initialised with (its spin count: 0 when passive,
  // 300000 by default: threads spin that long after each parallel region before they sleep).
  const Info info = RunInfo("OMP_DISPLAY_ENV=VERBOSE", dir);
  ASSERT_EQ(info.exit_code, 0) << info.err;
  const auto& t = info.json["tuning"];
  EXPECT_TRUE(t["enabled"].get<bool>());
  EXPECT_EQ(t["omp_wait_policy"], "PASSIVE");
  EXPECT_TRUE(t["omp_wait_policy_set_by_scal3r"].get<bool>());
  EXPECT_EQ(info.json["process_name"], "scal3r");  // re-executed under its own name, not /proc/self/exe's
  EXPECT_NE(info.err.find("GOMP_SPINCOUNT = '0'"), std::string::npos) << info.err;
  EXPECT_TRUE(t["heap_keeps_memory"].get<bool>());
  ASSERT_FALSE(t["openblas_core"].get<std::string>().empty()) << "the binary's BLAS is OpenBLAS";
  if (CpuHasAvx512()) {
    EXPECT_EQ(t["openblas_coretype"], "SKYLAKEX");
    EXPECT_TRUE(t["openblas_coretype_set_by_scal3r"].get<bool>());
    EXPECT_EQ(Lower(t["openblas_core"]), "skylakex");  // OpenBLAS runs the kernels it was given
  } else {
    EXPECT_FALSE(t["openblas_coretype_set_by_scal3r"].get<bool>());
  }
}

TEST(InfoCli, TheUsersSettingsWin) {
  const auto dir = testing::MakeTempDir("info_cli_user");
  const Info info = RunInfo("OMP_WAIT_POLICY=ACTIVE OPENBLAS_CORETYPE=Haswell OMP_DISPLAY_ENV=VERBOSE", dir);
  ASSERT_EQ(info.exit_code, 0) << info.err;
  const auto& t = info.json["tuning"];
  EXPECT_TRUE(t["enabled"].get<bool>());
  EXPECT_EQ(t["omp_wait_policy"], "ACTIVE");
  EXPECT_FALSE(t["omp_wait_policy_set_by_scal3r"].get<bool>());
  EXPECT_NE(info.err.find("OMP_WAIT_POLICY = 'ACTIVE'"), std::string::npos) << info.err;
  EXPECT_EQ(t["openblas_coretype"], "Haswell");
  EXPECT_FALSE(t["openblas_coretype_set_by_scal3r"].get<bool>());
  EXPECT_EQ(Lower(t["openblas_core"]), "haswell");
}

TEST(InfoCli, TuningOffLeavesTheLibrariesDefaults) {
  const auto dir = testing::MakeTempDir("info_cli_off");
  const Info info = RunInfo("SCAL3R_TUNING=off OMP_DISPLAY_ENV=VERBOSE", dir);
  ASSERT_EQ(info.exit_code, 0) << info.err;
  const auto& t = info.json["tuning"];
  EXPECT_FALSE(t["enabled"].get<bool>());
  EXPECT_EQ(t["omp_wait_policy"], "");
  EXPECT_FALSE(t["omp_wait_policy_set_by_scal3r"].get<bool>());
  EXPECT_FALSE(t["heap_keeps_memory"].get<bool>());
  EXPECT_NE(info.err.find("GOMP_SPINCOUNT = '300000'"), std::string::npos) << info.err;
}

}  // namespace
}  // namespace scal3r
