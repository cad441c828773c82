#include "scal3r/exe/command.h"

#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <utility>
#include <vector>

#include <exception>

#include "scal3r/dist/dist_options.h"
#include "scal3r/dist/group_error.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_tuning.h"

namespace scal3r {

ProgressLine::ProgressLine(std::string what, int every)
    : what_(std::move(what)), every_(every < 1 ? 1 : every), tty_(::isatty(2) != 0),
      start_(std::chrono::steady_clock::now()) {}

void ProgressLine::Update(int64_t done, int64_t total) {
  ++updates_;
  const bool last = total > 0 && done >= total;
  if (!tty_ && !last && updates_ % every_ != 0) return;
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double rate = s > 0 ? static_cast<double>(done) / s : 0.0;
  if (total <= 0) {  // a live input: no end known
    std::fprintf(stderr, "%s[%s] %lld frames  %.2f frames/s%s", tty_ ? "\r" : "", what_.c_str(),
                 static_cast<long long>(done), rate, tty_ ? "   " : "\n");
    std::fflush(stderr);
    return;
  }
  char eta[32] = "?";
  if (rate > 0) std::snprintf(eta, sizeof(eta), "%.0f s", static_cast<double>(total - done) / rate);
  std::fprintf(stderr, "%s[%s] %lld/%lld  %.2f frames/s  ETA %s%s", tty_ ? "\r" : "", what_.c_str(),
               static_cast<long long>(done), static_cast<long long>(total), rate, eta, tty_ && !last ? "   " : "\n");
  std::fflush(stderr);
}

nlohmann::ordered_json ProcessTuningJson() {
  const ProcessTuning t = GetProcessTuning();
  return {{"enabled", t.enabled},
          {"omp_wait_policy", t.omp_wait_policy},
          {"omp_wait_policy_set_by_scal3r", t.omp_wait_policy_set},
          {"openblas_coretype", t.openblas_coretype},
          {"openblas_coretype_set_by_scal3r", t.openblas_coretype_set},
          {"openblas_core", t.openblas_core},
          {"heap_keeps_memory", t.heap_keeps_memory}};
}

int SpawnSelf(std::vector<std::string> args, const std::vector<std::string>& env, const std::string& what,
              const std::vector<std::string>& unset) {
  std::vector<std::string> environment = env;
  for (char** e = environ; *e != nullptr; ++e) {
    const std::string entry = *e;
    const std::string name = entry.substr(0, entry.find('=') + 1);
    bool replaced = false;
    for (const std::string& x : env) replaced = replaced || x.rfind(name, 0) == 0;
    for (const std::string& x : unset) replaced = replaced || name == x + "=";
    if (!replaced) environment.push_back(entry);
  }
  std::vector<char*> argv, envp;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  for (std::string& e : environment) envp.push_back(e.data());
  envp.push_back(nullptr);
  pid_t pid = 0;
  SCAL3R_THROW_CHECK(posix_spawn(&pid, "/proc/self/exe", nullptr, nullptr, argv.data(), envp.data()) == 0)
      << "cannot start " << what;
  return static_cast<int>(pid);
}

int WaitForChild(int pid) {
  int status = 0;
  ::waitpid(static_cast<pid_t>(pid), &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

int RunGuarded(const std::function<int()>& body) {
  try {
    return body();
  } catch (const Error& e) {
    spdlog::error("{}", e.what());
    return kExitBadInput;
  } catch (const dist::GroupError& e) {
    // Another process of a multi-process run failed: not bad input, and not a bug here.
    spdlog::error("{}", e.what());
    return kExitFailure;
  } catch (const std::exception& e) {
    spdlog::critical("internal error: {}", e.what());
    return kExitFailure;
  }
}

std::optional<int> AddDistOptions(CLI::App& app, dist::DistOptions* o) {
  try {
    dist::ReadDistEnvironment(o);
  } catch (const Error& e) {
    spdlog::error("{}", e.what());
    return kExitBadInput;
  }
  app.add_option("--world-size", o->world_size, "Processes of a multi-process run (env WORLD_SIZE; 1: one process)")
      ->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--rank", o->rank, "This process's rank, 0 .. world size - 1 (env RANK)")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--local-rank", o->local_rank, "Rank on this node: the CUDA device (env LOCAL_RANK)")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--master-addr", o->master_addr, "Rank 0's address, where the rendezvous store listens (env MASTER_ADDR)")
      ->capture_default_str();
  app.add_option("--master-port", o->master_port, "Its port (env MASTER_PORT)")->check(CLI::Range(1, 65535))
      ->capture_default_str();
  app.add_option("--dist-backend", o->backend, "gloo or nccl (default: nccl on CUDA when built with it, else gloo)")
      ->check(CLI::IsMember({"gloo", "nccl"}));
  app.add_option("--dist-timeout", o->timeout_s, "Seconds the rendezvous and each collective may take before the "
                 "run ends with an error naming the rank")->check(CLI::PositiveNumber)->capture_default_str();
  return std::nullopt;
}

std::optional<int> ParseCommandLine(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? kExitSuccess : kExitBadInput;
  }
  return std::nullopt;
}

std::filesystem::path FindModelFile(const std::string& file) {
  std::string why;
  if (auto path = TryFindModelFile(file, &why)) return *path;
  throw Error(why);
}

std::optional<std::filesystem::path> TryFindModelFile(const std::string& file, std::string* why) {
  std::vector<std::filesystem::path> places;
  if (const char* env = std::getenv("SCAL3R_MODELS"); env != nullptr && *env != '\0') {
    places.push_back(env);
  } else {
    std::error_code ec;
    const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
    if (!ec) {
      places.push_back(exe.parent_path() / "models");
      places.push_back(exe.parent_path().parent_path() / "share" / "scal3r" / "models");
    }
#ifdef SCAL3R_SOURCE_MODELS_DIR
    places.push_back(SCAL3R_SOURCE_MODELS_DIR);
#endif
  }
  std::string searched;
  for (const auto& dir : places) {
    if (std::filesystem::is_regular_file(dir / file)) return dir / file;
    searched += (searched.empty() ? "" : ", ") + dir.string();
  }
  if (why != nullptr) {
    *why = "model file " + file + " not found (searched " + searched +
           "; set SCAL3R_MODELS to the folder that holds it, or pass --weights)";
  }
  return std::nullopt;
}

}  // namespace scal3r
