#include "scal3r/util/process_tuning.h"

#include <dlfcn.h>
#include <limits.h>
#include <malloc.h>
#include <sys/auxv.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace scal3r {
namespace {

// Plain data only: written by the pre-initialiser, before any constructor of this program runs.
struct TuningState {
  bool ran;
  bool enabled;
  bool heap_keeps_memory;
};
TuningState g_state;

// Names the pre-initialiser added to the environment before it re-executed the program.
constexpr char kAddedVariable[] = "SCAL3R_TUNED_ENV";

bool CpuHasAvx512() {
#if defined(__x86_64__) && defined(__GNUC__)
  __builtin_cpu_init();  // needed before constructors have run
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512cd") &&
         __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512dq") &&
         __builtin_cpu_supports("avx512vl");
#else
  return false;
#endif
}

std::string GetEnv(const char* name) {
  const char* value = std::getenv(name);
  return value == nullptr ? std::string() : std::string(value);
}

// getenv before libc's initialiser has run sees no environment: look in the kernel's one.
const char* FindVariable(char** envp, const char* name) {
  if (envp == nullptr) return std::getenv(name);
  const size_t length = std::strlen(name);
  for (char** e = envp; *e != nullptr; ++e) {
    if (std::strncmp(*e, name, length) == 0 && (*e)[length] == '=') return *e + length + 1;
  }
  return nullptr;
}

bool Contains(const std::string& list, const std::string& name) {
  return ("," + list + ",").find("," + name + ",") != std::string::npos;
}

}  // namespace

void TuneProcessBeforeLibraries(char** argv, char** envp) {
  if (g_state.ran) return;
  g_state.ran = true;
  const char* tuning = FindVariable(envp, "SCAL3R_TUNING");
  if (tuning != nullptr && std::strcmp(tuning, "off") == 0) return;
  g_state.enabled = true;
  // Large blocks from the heap (brk) instead of one mmap per block, and the heap never trimmed.
  g_state.heap_keeps_memory = mallopt(M_MMAP_MAX, 0) == 1 && mallopt(M_TRIM_THRESHOLD, -1) == 1 &&
                              mallopt(M_TOP_PAD, 64 << 20) == 1;

  // libc's own initialiser, which runs after this, resets the environment to the one the kernel
  // passed, so variables for the libraries are given by executing the program again with them
  // (before any library's initialiser has run, but after the loader mapped and relocated them:
  // ~0.17 s here). Not when the program was started through the dynamic loader by hand
  // (`ld.so ./scal3r`: no interpreter in the auxiliary vector, and /proc/self/exe is ld.so).
  if (argv == nullptr || envp == nullptr || getauxval(AT_BASE) == 0) return;
  static char assignments[2][64];
  static char marker[160];
  static char self[PATH_MAX];
  int num_added = 0;
  // The names an earlier tuned process listed stay listed.
  const char* previous = FindVariable(envp, kAddedVariable);
  std::snprintf(marker, sizeof(marker), "%s=%s", kAddedVariable, previous == nullptr ? "" : previous);
  const auto add = [&](const char* name, const char* value) {
    std::snprintf(assignments[num_added], sizeof(assignments[num_added]), "%s=%s", name, value);
    if (marker[sizeof(kAddedVariable)] != '\0') std::strncat(marker, ",", sizeof(marker) - std::strlen(marker) - 1);
    std::strncat(marker, name, sizeof(marker) - std::strlen(marker) - 1);
    ++num_added;
  };
  if (FindVariable(envp, "OMP_WAIT_POLICY") == nullptr) add("OMP_WAIT_POLICY", "PASSIVE");
  if (FindVariable(envp, "OPENBLAS_CORETYPE") == nullptr && CpuHasAvx512()) add("OPENBLAS_CORETYPE", "SKYLAKEX");
  if (num_added == 0) return;
  int n = 0;
  while (envp[n] != nullptr) ++n;
  char** env = static_cast<char**>(std::malloc(sizeof(char*) * static_cast<size_t>(n + num_added + 2)));
  if (env == nullptr) return;
  int k = 0;
  for (int i = 0; i < n; ++i) {
    if (std::strncmp(envp[i], kAddedVariable, sizeof(kAddedVariable) - 1) == 0 &&
        envp[i][sizeof(kAddedVariable) - 1] == '=') {
      continue;  // replaced below
    }
    env[k++] = envp[i];
  }
  for (int i = 0; i < num_added; ++i) env[k++] = assignments[i];
  env[k++] = marker;
  env[k] = nullptr;
  // The program's own path, so that the new image keeps its name (ps, pgrep; /proc/self/exe would
  // name it "exe"); /proc/self/exe itself if the path cannot be had or the file is gone.
  const ssize_t length = readlink("/proc/self/exe", self, sizeof(self) - 1);
  const char* path = "/proc/self/exe";
  if (length > 0 && static_cast<size_t>(length) < sizeof(self) - 1) {
    self[length] = '\0';
    if (std::strstr(self, " (deleted)") == nullptr) path = self;
  }
  execve(path, argv, env);
  std::free(env);  // the exec failed (no /proc): run on with the libraries' defaults
}

std::vector<std::string> VariablesAddedByTuning() {
  std::vector<std::string> names;
  const std::string added = GetEnv(kAddedVariable);
  if (added.empty()) return names;
  names.push_back(kAddedVariable);
  size_t start = 0;
  while (start <= added.size()) {
    const size_t comma = std::min(added.find(',', start), added.size());
    if (comma > start) names.push_back(added.substr(start, comma - start));
    start = comma + 1;
  }
  return names;
}

ProcessTuning GetProcessTuning() {
  ProcessTuning t;
  t.enabled = g_state.enabled;
  const std::string added = GetEnv(kAddedVariable);
  t.omp_wait_policy = GetEnv("OMP_WAIT_POLICY");
  t.omp_wait_policy_set = t.enabled && Contains(added, "OMP_WAIT_POLICY") && t.omp_wait_policy == "PASSIVE";
  t.openblas_coretype = GetEnv("OPENBLAS_CORETYPE");
  t.openblas_coretype_set =
      t.enabled && Contains(added, "OPENBLAS_CORETYPE") && t.openblas_coretype == "SKYLAKEX";
  t.heap_keeps_memory = g_state.heap_keeps_memory;
  using CoreName = char* (*)();
  const auto core_name = reinterpret_cast<CoreName>(dlsym(RTLD_DEFAULT, "openblas_get_corename"));
  if (core_name != nullptr && core_name() != nullptr) t.openblas_core = core_name();
  return t;
}

}  // namespace scal3r
