// Runs the scal3r binary (SCAL3R_BINARY, set by CMake) in a shell and captures its output.
#pragma once

#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "scal3r/util/file_util.h"

namespace scal3r {
namespace testing {

struct CliResult {
  int exit_code = -1;
  std::string out;  // stdout
  std::string err;  // stderr
};

inline std::string ShellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) {
    if (c == '\'') {
      q += "'\\''";
    } else {
      q += c;
    }
  }
  return q + "'";
}

// Runs `scal3r args...`; stdout and stderr go through files in `dir`.
inline CliResult RunScal3r(const std::vector<std::string>& args, const std::filesystem::path& dir) {
  std::string command = ShellQuote(SCAL3R_BINARY);
  for (const auto& a : args) command += " " + ShellQuote(a);
  const auto out = dir / "stdout.txt";
  const auto err = dir / "stderr.txt";
  command += " > " + ShellQuote(out.string()) + " 2> " + ShellQuote(err.string());
  const int status = std::system(command.c_str());
  CliResult result;
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  result.out = ReadFileToString(out);
  result.err = ReadFileToString(err);
  return result;
}

}  // namespace testing
}  // namespace scal3r
