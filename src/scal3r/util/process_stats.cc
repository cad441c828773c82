#include "scal3r/util/process_stats.h"

#include <dlfcn.h>

#include <fstream>
#include <string>

namespace scal3r {
namespace {

int64_t StatusField(const std::string& field) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.compare(0, field.size(), field) == 0 && line.size() > field.size() &&
        line[field.size()] == ':') {
      return std::stoll(line.substr(field.size() + 1)) * 1024;  // the value is in kB
    }
  }
  return 0;
}

}  // namespace

int64_t CurrentRssBytes() { return StatusField("VmRSS"); }
int64_t PeakRssBytes() { return StatusField("VmHWM"); }

int SetOpenBlasThreads(int threads) {
  using Setter = void (*)(int);
  using Getter = int (*)();
  const auto set = reinterpret_cast<Setter>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"));
  const auto get = reinterpret_cast<Getter>(dlsym(RTLD_DEFAULT, "openblas_get_num_threads"));
  if (set == nullptr || get == nullptr) return -1;
  const int previous = get();
  set(threads);
  return previous;
}

}  // namespace scal3r
