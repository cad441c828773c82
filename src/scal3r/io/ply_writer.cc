#include "scal3r/io/ply_writer.h"

#include <string>

#include "scal3r/util/file_util.h"

namespace scal3r {

void WritePly(const std::filesystem::path& path, const std::vector<ColoredPoint>& points) {
  WriteFileAtomically(path, [&](std::ostream& out) {
    const std::string header = "ply\nformat binary_little_endian 1.0\ncomment written by scal3r\nelement vertex " +
                               std::to_string(points.size()) +
                               "\nproperty float x\nproperty float y\nproperty float z\n"
                               "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    for (const ColoredPoint& p : points) {
      out.write(reinterpret_cast<const char*>(p.position.data()), 3 * sizeof(float));  // x86: little endian
      const uint8_t rgb[3] = {p.r, p.g, p.b};
      out.write(reinterpret_cast<const char*>(rgb), 3);
    }
  });
}

}  // namespace scal3r
