#include "scal3r/util/file_util.h"

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include <unistd.h>

#include "scal3r/util/logging.h"

namespace scal3r {

void WriteFileAtomically(const std::filesystem::path& path, const std::string& content) {
  WriteFileAtomically(path, [&](std::ostream& out) {
    out.write(content.data(), static_cast<std::streamsize>(content.size()));
  });
}

void WriteFileAtomically(const std::filesystem::path& path,
                         const std::function<void(std::ostream&)>& write) {
  const std::filesystem::path tmp =
      path.string() + ".tmp." + std::to_string(static_cast<long long>(::getpid()));
  const auto discard = [&] {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
  };
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    SCAL3R_THROW_CHECK(out.good())
        << "cannot write " << path.string() << ": " << std::strerror(errno);
    try {
      write(out);
    } catch (...) {
      out.close();
      discard();
      throw;
    }
    out.flush();
    if (!out.good()) {
      out.close();
      discard();
      SCAL3R_THROW() << "cannot write " << path.string() << ": write failed (disk full?)";
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    discard();
    SCAL3R_THROW() << "cannot write " << path.string() << ": " << ec.message();
  }
}

std::string ReadFileToString(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  SCAL3R_THROW_CHECK(in.good()) << "cannot open " << path.string() << ": " << std::strerror(errno);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace scal3r
