// Subcommands of the scal3r binary. Each is `int RunXxx(int argc, char** argv)` where argv[0] is
// the subcommand's own name; it parses its flags, calls the library and returns the exit code:
// 0 success, 2 bad input or usage, 1 internal failure.
#pragma once

#include <functional>
#include <optional>
#include <string>

#include <CLI/CLI.hpp>

namespace scal3r {

constexpr int kExitSuccess = 0;
constexpr int kExitFailure = 1;
constexpr int kExitBadInput = 2;

int RunEval(int argc, char** argv);
int RunCheckpoint(int argc, char** argv);
int RunBench(int argc, char** argv);
int RunTrain(int argc, char** argv);
int RunPgo(int argc, char** argv);
int RunRun(int argc, char** argv);
int RunExportFrames(int argc, char** argv);
int RunSynth(int argc, char** argv);

// Runs `body` and turns exceptions into exit codes: scal3r::Error (bad input) -> 2 with a one-line
// "error: ..." message, any other exception -> 1.
int RunGuarded(const std::function<int()>& body);

// Parses the command line into `app`. Returns the exit code when parsing ends the command (0 for
// --help, 2 for a usage error, after CLI11 printed the message), nullopt to go on.
std::optional<int> ParseCommandLine(CLI::App& app, int argc, char** argv);

}  // namespace scal3r
