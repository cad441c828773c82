// scal3r info: what this machine and process give the model: CPU, cores, the process tuning
// (util/process_tuning.h) as the libraries see it, libtorch's threads, the embedded models found.
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/exe/command.h"
#include "scal3r/util/process_tuning.h"

namespace scal3r {
namespace {

std::string CpuInfoField(const std::string& field) {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.compare(0, field.size(), field) != 0) continue;
    const size_t colon = line.find(':');
    if (colon == std::string::npos) continue;
    const size_t start = line.find_first_not_of(' ', colon + 1);
    return start == std::string::npos ? "" : line.substr(start);
  }
  return "";
}

bool HasFlag(const std::string& flags, const std::string& flag) {
  return (" " + flags + " ").find(" " + flag + " ") != std::string::npos;
}

}  // namespace

int RunInfo(int argc, char** argv) {
  CLI::App app("What this machine and process give the model: CPU, threads, library tuning, models.", "scal3r info");
  bool json_out = false;
  app.add_flag("--json", json_out, "Print JSON");
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    const ProcessTuning t = GetProcessTuning();
    const std::string flags = CpuInfoField("flags");
    nlohmann::ordered_json j;
    j["cpu"] = CpuInfoField("model name");
    j["cores"] = std::thread::hardware_concurrency();
    j["avx512"] = HasFlag(flags, "avx512f");
    j["avx512_bf16"] = HasFlag(flags, "avx512_bf16");
    j["torch_threads"] = torch::get_num_threads();
    std::string comm;
    std::getline(std::ifstream("/proc/self/comm") >> std::ws, comm);
    j["process_name"] = comm;  // the tuning's re-exec keeps the program's name
    j["tuning"] = ProcessTuningJson();
    for (const char* file : {kEmbeddedModelFile, kEmbeddedLoopModelFile}) {
      const auto path = TryFindModelFile(file);
      j["models"][file] = path ? nlohmann::ordered_json(path->string()) : nlohmann::ordered_json(nullptr);
    }
    if (json_out) {
      std::printf("%s\n", j.dump(2).c_str());
      return kExitSuccess;
    }
    const auto or_unset = [](const std::string& v) { return v.empty() ? std::string("unset") : v; };
    std::printf("cpu               %s (%u cores%s%s)\n", j["cpu"].get<std::string>().c_str(),
                std::thread::hardware_concurrency(), j["avx512"].get<bool>() ? ", AVX-512" : "",
                j["avx512_bf16"].get<bool>() ? ", bf16" : "");
    std::printf("torch threads     %d\n", torch::get_num_threads());
    std::printf("tuning            %s (SCAL3R_TUNING=off to switch off)\n", t.enabled ? "on" : "off");
    std::printf("OMP_WAIT_POLICY   %s%s\n", or_unset(t.omp_wait_policy).c_str(), t.omp_wait_policy_set ? " (set by scal3r)" : "");
    std::printf("OpenBLAS kernels  %s (OPENBLAS_CORETYPE %s%s)\n", or_unset(t.openblas_core).c_str(),
                or_unset(t.openblas_coretype).c_str(), t.openblas_coretype_set ? ", set by scal3r" : "");
    std::printf("heap              %s\n", t.heap_keeps_memory ? "large blocks kept in the process (no mmap, no trim)" : "glibc defaults");
    for (const auto& [file, path] : j["models"].items()) {
      std::printf("model             %s: %s\n", file.c_str(), path.is_null() ? "not found" : path.get<std::string>().c_str());
    }
    return kExitSuccess;
  });
}

}  // namespace scal3r
