// Test helpers: where the shared reference data lives, and how tests skip without it.
//
// Users clone the repository without ../shared; tests that need it call
// SCAL3R_SKIP_IF_MISSING(dir) and are skipped with the reason. .ci/run refuses to run without
// ../shared, so in CI these tests always run.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <unistd.h>

#include <gtest/gtest.h>

namespace scal3r {
namespace testing {

// The shared folder: $SCAL3R_SHARED_DIR if set, else <source dir>/../shared.
inline std::filesystem::path SharedDir() {
  if (const char* env = std::getenv("SCAL3R_SHARED_DIR"); env != nullptr && *env != '\0') {
    return env;
  }
  return std::filesystem::path(SCAL3R_SOURCE_DIR) / ".." / "shared";
}

// A data folder taken from the environment variable `env_var` when set, else `default_relative`
// resolved against SharedDir() (for example "data/trajectories").
inline std::filesystem::path DataDir(const char* env_var, const std::string& default_relative) {
  if (const char* env = std::getenv(env_var); env != nullptr && *env != '\0') {
    return env;
  }
  return SharedDir() / default_relative;
}

// A fresh, empty temporary folder for one test, below the build's test output folder.
inline std::filesystem::path MakeTempDir(const std::string& name) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("scal3r_test_" + name + "_" +
                                                std::to_string(static_cast<long long>(::getpid())));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

// Runs `command` in a shell; returns its stdout and stderr, the exit status in *status (as
// pclose gives it: 0 for success).
inline std::string RunShellCommand(const std::string& command, int* status) {
  std::string output;
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  char buffer[4096];
  while (pipe != nullptr && fgets(buffer, sizeof(buffer), pipe) != nullptr) output += buffer;
  *status = pipe == nullptr ? -1 : pclose(pipe);
  return output;
}

// Debian's colmap, run headless (the export tests check our models with it); false when absent.
inline bool HaveColmap() {
  int status = 0;
  RunShellCommand("colmap help", &status);
  return status == 0;
}
inline std::string RunColmap(const std::string& args, int* status) {
  return RunShellCommand("QT_QPA_PLATFORM=offscreen colmap " + args, status);
}

}  // namespace testing
}  // namespace scal3r

// Skips the current test with a clear reason when `dir` does not exist.
#define SCAL3R_SKIP_IF_MISSING(dir)                                                        \
  if (!std::filesystem::exists(dir)) {                                                     \
    GTEST_SKIP() << "reference data not found at " << (dir).string()                       \
                 << " (clone the repository next to ../shared or set SCAL3R_SHARED_DIR)"; \
  }
