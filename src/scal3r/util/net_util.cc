#include "scal3r/util/net_util.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "scal3r/util/logging.h"

namespace scal3r {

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

}  // namespace scal3r
