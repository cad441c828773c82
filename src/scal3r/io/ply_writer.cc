#include "scal3r/io/ply_writer.h"

#include <algorithm>
#include <cstring>
#include <string>

#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {

void WritePly(const std::filesystem::path& path, const std::vector<ColoredPoint>& points) {
  const bool sources = std::any_of(points.begin(), points.end(), [](const ColoredPoint& p) { return p.frame >= 0; });
  size_t i = 0;
  WritePly(path, static_cast<int64_t>(points.size()), sources, [&](ColoredPoint* p) {
    if (i >= points.size()) return false;
    *p = points[i++];
    return true;
  });
}

void WritePly(const std::filesystem::path& path, int64_t count, bool sources,
              const std::function<bool(ColoredPoint*)>& next) {
  WriteFileAtomically(path, [&](std::ostream& out) {
    const std::string header = "ply\nformat binary_little_endian 1.0\ncomment written by scal3r\nelement vertex " +
                               std::to_string(count) +
                               "\nproperty float x\nproperty float y\nproperty float z\n"
                               "property uchar red\nproperty uchar green\nproperty uchar blue\n" +
                               (sources ? "property int frame\nproperty float u\nproperty float v\n" : "") +
                               "end_header\n";
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    int64_t written = 0;
    for (ColoredPoint p; next(&p); ++written) {
      out.write(reinterpret_cast<const char*>(p.position.data()), 3 * sizeof(float));  // x86: little endian
      const uint8_t rgb[3] = {p.r, p.g, p.b};
      out.write(reinterpret_cast<const char*>(rgb), 3);
      if (sources) {
        out.write(reinterpret_cast<const char*>(&p.frame), sizeof(int32_t));
        out.write(reinterpret_cast<const char*>(&p.u), sizeof(float));
        out.write(reinterpret_cast<const char*>(&p.v), sizeof(float));
      }
    }
    SCAL3R_THROW_CHECK(written == count) << path.string() << ": " << written << " points written, the header says "
                                         << count;
  });
}

std::vector<ColoredPoint> ReadPly(const std::filesystem::path& path) {
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(path)) << path.string() << ": point cloud not found";
  const std::string data = ReadFileToString(path);
  const size_t end = data.find("end_header\n");
  SCAL3R_THROW_CHECK(data.rfind("ply\n", 0) == 0 && end != std::string::npos) << path.string() << ": not a PLY file";
  const size_t body = end + std::string("end_header\n").size();
  std::vector<std::string> lines;
  for (size_t pos = 0; pos < end;) {
    const size_t nl = data.find('\n', pos);
    lines.push_back(data.substr(pos, nl - pos));
    pos = nl + 1;
  }
  int64_t count = -1;
  std::vector<std::string> properties;
  for (const std::string& line : lines) {
    if (line.rfind("element vertex ", 0) == 0) {
      const std::string n = line.substr(15);
      SCAL3R_THROW_CHECK(!n.empty() && n.size() <= 18 && n.find_first_not_of("0123456789") == std::string::npos)
          << path.string() << ": '" << line << "' (not a vertex count)";
      count = std::stoll(n);
    } else if (line.rfind("element ", 0) == 0) {
      SCAL3R_THROW_CHECK(false) << path.string() << ": unexpected '" << line << "' (only vertices are read)";
    } else if (line.rfind("property ", 0) == 0) {
      properties.push_back(line.substr(9));
    } else if (line.rfind("format ", 0) == 0) {
      SCAL3R_THROW_CHECK(line == "format binary_little_endian 1.0")
          << path.string() << ": '" << line << "' (only binary_little_endian is read)";
    }
  }
  const std::vector<std::string> expected = {"float x", "float y", "float z", "uchar red", "uchar green", "uchar blue"};
  std::vector<std::string> with_sources = expected;
  with_sources.insert(with_sources.end(), {"int frame", "float u", "float v"});
  const bool sources = properties == with_sources;
  SCAL3R_THROW_CHECK(count >= 0 && (properties == expected || sources))
      << path.string() << ": expected vertices with float x, y, z, uchar red, green, blue (and int frame, float u, v)";
  const size_t stride = sources ? 27 : 15;
  SCAL3R_THROW_CHECK(static_cast<size_t>(count) <= (data.size() - body) / stride &&
                     data.size() - body == static_cast<size_t>(count) * stride)
      << path.string() << ": " << data.size() - body << " bytes of vertex data for " << count << " vertices";
  std::vector<ColoredPoint> points(static_cast<size_t>(count));
  for (size_t i = 0; i < points.size(); ++i) {
    const char* p = data.data() + body + stride * i;
    std::memcpy(points[i].position.data(), p, 12);
    points[i].r = static_cast<uint8_t>(p[12]);
    points[i].g = static_cast<uint8_t>(p[13]);
    points[i].b = static_cast<uint8_t>(p[14]);
    if (sources) {
      std::memcpy(&points[i].frame, p + 15, 4);
      std::memcpy(&points[i].u, p + 19, 4);
      std::memcpy(&points[i].v, p + 23, 4);
    }
  }
  return points;
}

}  // namespace scal3r
