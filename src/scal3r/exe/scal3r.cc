// The scal3r binary: one executable, one subcommand per tool.
#include <cstdio>
#include <cstring>
#include <string>
#include <utility>
#include <vector>

#include "scal3r/exe/command.h"
#include "scal3r/util/logging.h"

namespace {

struct Command {
  const char* name;
  int (*run)(int, char**);
  const char* help;
};

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {
      {"run", &scal3r::RunRun, "Online reconstruction of an image folder or a video"},
      {"eval", &scal3r::RunEval, "APE/RPE of a trajectory against a reference, as evo computes them"},
      {"checkpoint", &scal3r::RunCheckpoint, "Inspect or convert .pth / .ckpt / .safetensors files"},
      {"pgo", &scal3r::RunPgo, "Optimise a g2o pose graph (cost in the Ceres convention)"},
      {"export", &scal3r::RunExport, "Export a run for COLMAP (sparse model) or nerfstudio (transforms.json)"},
      {"report", &scal3r::RunReport, "A run's self-contained HTML report: plots and a 3-D viewer"},
      {"export-frames", &scal3r::RunExportFrames, "Write the frames of a tensor file as PNG images"},
      {"synth", &scal3r::RunSynth, "Render a synthetic sequence with exact ground truth (offscreen)"},
      {"train", &scal3r::RunTrain, "Train a backbone or the relative-pose tokens on TartanAir / synthetic folders"},
      {"train-loop", &scal3r::RunTrainLoop, "Train the loop-closure descriptor (DINOv2 + SALAD) on synthetic places"},
      {"demo", &scal3r::RunDemo, "Embedded model on a held-out synthetic loop: four variants scored side by side"},
      {"benchmark", &scal3r::RunBenchmarkCommand, "The paper's evaluation on KITTI, vKITTI 2, Sintel, TUM, ScanNet, 7-Scenes (resumable, sharded)"},
      {"bench", &scal3r::RunBench, "Benchmarks: checkpoint, forward, pgo, loop, train, synth, soak"},
      {"info", &scal3r::RunInfo, "This machine and process: CPU, threads, library tuning, embedded models"},
  };
  return commands;
}

void PrintUsage(std::FILE* out) {
  std::fprintf(out,
               "scal3r %s: native Scal3R, scalable online 3D reconstruction\n\n"
               "usage: scal3r <command> [options]   (scal3r <command> --help for its options)\n\n"
               "commands:\n",
               SCAL3R_VERSION);
  for (const Command& command : Commands()) {
    std::fprintf(out, "  %-14s %s\n", command.name, command.help);
  }
}

}  // namespace

int main(int argc, char** argv) {
  scal3r::InitLogging(1);
  if (argc < 2) {
    PrintUsage(stderr);
    return scal3r::kExitBadInput;
  }
  const std::string name = argv[1];
  if (name == "-h" || name == "--help" || name == "help") {
    PrintUsage(stdout);
    return scal3r::kExitSuccess;
  }
  if (name == "--version" || name == "version") {
    std::printf("scal3r %s\n", SCAL3R_VERSION);
    return scal3r::kExitSuccess;
  }
  for (const Command& command : Commands()) {
    if (name == command.name) return command.run(argc - 1, argv + 1);
  }
  std::fprintf(stderr, "error: unknown command '%s'\n\n", name.c_str());
  PrintUsage(stderr);
  return scal3r::kExitBadInput;
}
