#include "scal3r/dist/dist_options.h"

#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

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

int FreeLoopbackPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  SCAL3R_THROW_CHECK(fd >= 0) << "cannot open a socket";
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(a);
  const bool ok = ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0 &&
                  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0;
  ::close(fd);
  SCAL3R_THROW_CHECK(ok) << "no free port on 127.0.0.1";
  return ntohs(a.sin_port);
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
