// Subcommands of the scal3r binary. Each is `int RunXxx(int argc, char** argv)` where argv[0] is
// the subcommand's own name; it parses its flags, calls the library and returns the exit code:
// 0 success, 2 bad input or usage, 1 internal failure.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

namespace scal3r {

constexpr int kExitSuccess = 0;
constexpr int kExitFailure = 1;
constexpr int kExitBadInput = 2;

int RunEval(int argc, char** argv);
int RunCheckpoint(int argc, char** argv);
int RunBench(int argc, char** argv);
int RunInfo(int argc, char** argv);

// This process's tuning (util/process_tuning.h) for run.json, bench JSON and `scal3r info --json`.
nlohmann::ordered_json ProcessTuningJson();
int RunTrain(int argc, char** argv);
int RunTrainLoop(int argc, char** argv);
int RunPgo(int argc, char** argv);
int RunRun(int argc, char** argv);
int RunExportFrames(int argc, char** argv);
int RunExport(int argc, char** argv);
int RunReport(int argc, char** argv);
int RunSynth(int argc, char** argv);
int RunDemo(int argc, char** argv);
int RunBenchmarkCommand(int argc, char** argv);

// The embedded demonstration model (models/ in the repository; trained on synthetic worlds only).
constexpr const char* kEmbeddedModelFile = "scal3r-synth.safetensors";
// Its loop-closure descriptor (DINOv2 + SALAD trained by `scal3r train-loop`), found the same way.
constexpr const char* kEmbeddedLoopModelFile = "scal3r-synth-loop.safetensors";
// Where a file of models/ is found: $SCAL3R_MODELS (only there, when set), next to the binary
// (models/), under the install prefix (<prefix>/share/scal3r/models beside <prefix>/bin), and in the
// source tree the binary was built from. Throws scal3r::Error listing the places searched.
std::filesystem::path FindModelFile(const std::string& file);
// The same without throwing: nullopt and *why (the places searched) when it is not found.
std::optional<std::filesystem::path> TryFindModelFile(const std::string& file, std::string* why = nullptr);

// Progress of long work on stderr: "[what] done/total  rate frames/s  ETA s" ("[what] done frames
// rate frames/s" when the total is unknown, total <= 0: a live input). On a terminal one line
// is rewritten in place; otherwise a line is printed every `every` updates and at the end.
class ProgressLine {
 public:
  explicit ProgressLine(std::string what, int every = 1);
  void Update(int64_t done, int64_t total);

 private:
  std::string what_;
  int every_;
  bool tty_;
  int64_t updates_ = 0;
  std::chrono::steady_clock::time_point start_;
};

// Starts this binary (/proc/self/exe) with `args` (argv[0] included) in a child process; its
// environment is this one's, with `env` ("NAME=value") replacing entries of the same name.
// Throws scal3r::Error naming `what` when it cannot start. WaitForChild: its exit code (128 +
// the signal when it was killed).
// `unset`: variables of this process's environment the child does not get.
int SpawnSelf(std::vector<std::string> args, const std::vector<std::string>& env, const std::string& what,
              const std::vector<std::string>& unset = {});
int WaitForChild(int pid);

// Runs `body` and turns exceptions into exit codes: scal3r::Error (bad input) -> 2 with a one-line
// "error: ..." message, any other exception -> 1.
int RunGuarded(const std::function<int()>& body);

namespace dist {
struct DistOptions;
}
// The multi-process flags of `train` and `benchmark` (--world-size, --rank, --local-rank,
// --master-addr, --master-port, --dist-backend, --dist-timeout), defaulting to torchrun's
// environment (dist::ReadDistEnvironment; flags win). Returns the exit code when the environment
// holds a bad value (after printing the error naming it), nullopt to go on.
std::optional<int> AddDistOptions(CLI::App& app, dist::DistOptions* options);

// Parses the command line into `app`. Returns the exit code when parsing ends the command (0 for
// --help, 2 for a usage error, after CLI11 printed the message), nullopt to go on.
std::optional<int> ParseCommandLine(CLI::App& app, int argc, char** argv);

}  // namespace scal3r
