#include "scal3r/dist/dist_options.h"

#include <cerrno>
#include <cstdlib>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace dist {
namespace {

int ParseEnvInt(const char* name, int lo, int hi) {
  const char* v = std::getenv(name);
  char* end = nullptr;
  errno = 0;
  const long x = std::strtol(v, &end, 10);
  SCAL3R_THROW_CHECK(end != v && *end == '\0' && errno == 0 && x >= lo && x <= hi)
      << "environment variable " << name << "='" << v << "' is not an integer in [" << lo << ", " << hi << "]";
  return static_cast<int>(x);
}

}  // namespace

bool DistOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(world_size, 1);
  SCAL3R_CHECK_OPTION_GE(rank, 0);
  SCAL3R_CHECK_OPTION_LT(rank, world_size);
  SCAL3R_CHECK_OPTION_GE(local_rank, 0);
  SCAL3R_CHECK_OPTION_GT(master_port, 0);
  SCAL3R_CHECK_OPTION_LE(master_port, 65535);
  SCAL3R_CHECK_OPTION_GT(timeout_s, 0.0);
  return true;
}

void ReadDistEnvironment(DistOptions* o) {
  if (std::getenv("WORLD_SIZE") != nullptr) o->world_size = ParseEnvInt("WORLD_SIZE", 1, 1 << 20);
  if (std::getenv("RANK") != nullptr) o->rank = ParseEnvInt("RANK", 0, (1 << 20) - 1);
  if (std::getenv("LOCAL_RANK") != nullptr) o->local_rank = ParseEnvInt("LOCAL_RANK", 0, (1 << 20) - 1);
  if (std::getenv("MASTER_PORT") != nullptr) o->master_port = ParseEnvInt("MASTER_PORT", 1, 65535);
  if (const char* a = std::getenv("MASTER_ADDR"); a != nullptr) {
    SCAL3R_THROW_CHECK(*a != '\0') << "environment variable MASTER_ADDR is empty";
    o->master_addr = a;
  }
}

bool HaveNccl() {
#ifdef USE_C10D_NCCL
  return true;
#else
  return false;
#endif
}

}  // namespace dist
}  // namespace scal3r
