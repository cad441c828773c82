// Runs the scal3r binary (SCAL3R_BINARY, set by CMake) in a shell and captures its output.
#pragma once

#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "scal3r/util/file_util.h"
#include "scal3r/util/net_util.h"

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

using ::scal3r::FreeLoopbackPort;  // util/net_util.h

// Starts `scal3r args...` in the background with extra environment variables ("NAME=value");
// stdout and stderr go to dir/<tag>.out and dir/<tag>.err. Returns the pid.
inline pid_t SpawnScal3r(const std::vector<std::string>& args, const std::vector<std::string>& env,
                         const std::filesystem::path& dir, const std::string& tag) {
  const std::string out = (dir / (tag + ".out")).string(), err = (dir / (tag + ".err")).string();
  const pid_t pid = ::fork();
  if (pid == 0) {
    for (const std::string& e : env) ::putenv(const_cast<char*>(e.c_str()));
    const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int r = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(o, 1);
    ::dup2(r, 2);
    std::vector<char*> argv;
    const std::string binary = SCAL3R_BINARY;
    argv.push_back(const_cast<char*>(binary.c_str()));
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(binary.c_str(), argv.data());
    ::_exit(127);
  }
  return pid;
}

// The exit code of a spawned process (-signal when killed by one), or -1000 when it did not end
// within `seconds` (it is then killed).
inline int WaitForExit(pid_t pid, double seconds) {
  const auto start = std::chrono::steady_clock::now();
  int status = 0;
  while (::waitpid(pid, &status, WNOHANG) == 0) {
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() > seconds) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      return -1000;
    }
    ::usleep(20000);
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
}

}  // namespace testing
}  // namespace scal3r
