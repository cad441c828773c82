#include "scal3r/io/trajectory_io.h"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <string_view>
#include <vector>

#include <Eigen/Geometry>

#include "scal3r/geometry/rotation.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

// Splits `line` into fields at any of `separators` (runs of whitespace count as one separator;
// with ',' every comma separates and surrounding blanks are trimmed).
std::vector<std::string_view> SplitFields(std::string_view line, bool comma_separated) {
  std::vector<std::string_view> fields;
  const auto is_blank = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v'; };
  if (!comma_separated) {
    size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && is_blank(line[i])) ++i;
      if (i >= line.size()) break;
      size_t j = i;
      while (j < line.size() && !is_blank(line[j])) ++j;
      fields.push_back(line.substr(i, j - i));
      i = j;
    }
    return fields;
  }
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    std::string_view field = line.substr(start, comma == std::string_view::npos ? std::string_view::npos : comma - start);
    while (!field.empty() && is_blank(field.front())) field.remove_prefix(1);
    while (!field.empty() && is_blank(field.back())) field.remove_suffix(1);
    fields.push_back(field);
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return fields;
}

// Parses a whole field as a finite double; false if it is not one.
bool ParseDouble(std::string_view field, double* value) {
  if (!field.empty() && field.front() == '+') field.remove_prefix(1);
  if (field.empty()) return false;
  const char* end = field.data() + field.size();
  const auto result = std::from_chars(field.data(), end, *value);
  return result.ec == std::errc() && result.ptr == end && std::isfinite(*value);
}

bool IsCommentOrBlank(std::string_view line) {
  for (const char c : line) {
    if (c == '#') return true;
    if (c != ' ' && c != '\t' && c != '\r' && c != '\f' && c != '\v') return false;
  }
  return true;
}

struct ParsedLine {
  std::vector<double> values;
  size_t line_number = 0;
};

// Reads `path` line by line. `min_fields`/`max_fields` bound the number of fields of a data line;
// `allow_header` skips a first data line whose first field is not a number (EuRoC CSV header).
std::vector<ParsedLine> ParseNumericLines(const std::filesystem::path& path, size_t min_fields,
                                          size_t max_fields, bool comma_separated,
                                          bool allow_header, size_t used_fields) {
  std::ifstream in(path);
  SCAL3R_THROW_CHECK(in.good()) << "cannot open " << path.string() << ": " << std::strerror(errno);
  std::vector<ParsedLine> lines;
  std::string line;
  size_t line_number = 0;
  bool seen_data = false;
  while (std::getline(in, line)) {
    ++line_number;
    if (IsCommentOrBlank(line)) continue;
    const std::vector<std::string_view> fields = SplitFields(line, comma_separated);
    double first = 0.0;
    if (allow_header && !seen_data && !ParseDouble(fields.front(), &first)) {
      seen_data = true;  // the header row
      continue;
    }
    seen_data = true;
    SCAL3R_THROW_CHECK(fields.size() >= min_fields && fields.size() <= max_fields)
        << path.string() << ":" << line_number << ": expected "
        << (min_fields == max_fields ? std::to_string(min_fields)
                                     : "at least " + std::to_string(min_fields))
        << " numbers, got " << fields.size() << " fields";
    ParsedLine parsed;
    parsed.line_number = line_number;
    parsed.values.resize(used_fields);
    for (size_t k = 0; k < used_fields; ++k) {
      SCAL3R_THROW_CHECK(ParseDouble(fields[k], &parsed.values[k]))
          << path.string() << ":" << line_number << ": field " << (k + 1) << " '" << fields[k]
          << "' is not a finite number";
    }
    lines.push_back(std::move(parsed));
  }
  SCAL3R_THROW_CHECK(!in.bad()) << "error while reading " << path.string();
  SCAL3R_THROW_CHECK(!lines.empty()) << path.string() << ": no poses in file";
  return lines;
}

Eigen::Matrix4d PoseFromQuaternion(const std::filesystem::path& path, size_t line_number,
                                   const Eigen::Vector3d& translation,
                                   const Eigen::Quaterniond& rotation) {
  const double norm_sq = rotation.squaredNorm();
  SCAL3R_THROW_CHECK(norm_sq > 1e-20)
      << path.string() << ":" << line_number << ": quaternion is zero";
  Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
  pose.topLeftCorner<3, 3>() = RotationMatrixFromQuaternion(rotation);
  pose.topRightCorner<3, 1>() = translation;
  return pose;
}

void AppendDouble(std::string* out, double value) { out->append(FormatDouble(value)); }

}  // namespace

TrajectoryFormat TrajectoryFormatFromString(const std::string& name) {
  if (name == "tum") return TrajectoryFormat::kTum;
  if (name == "kitti") return TrajectoryFormat::kKitti;
  if (name == "euroc") return TrajectoryFormat::kEuroc;
  SCAL3R_THROW() << "unknown trajectory format '" << name << "' (expected kitti, tum or euroc)";
}

std::string ToString(TrajectoryFormat format) {
  switch (format) {
    case TrajectoryFormat::kTum:
      return "tum";
    case TrajectoryFormat::kKitti:
      return "kitti";
    case TrajectoryFormat::kEuroc:
      return "euroc";
  }
  return "unknown";
}

Trajectory ReadTumTrajectory(const std::filesystem::path& path) {
  Trajectory trajectory;
  for (const ParsedLine& line : ParseNumericLines(path, 8, 8, false, false, 8)) {
    const auto& v = line.values;
    trajectory.timestamps_s.push_back(v[0]);
    trajectory.world_from_cam.push_back(PoseFromQuaternion(
        path, line.line_number, Eigen::Vector3d(v[1], v[2], v[3]),
        QuaternionFromXyzw(v[4], v[5], v[6], v[7])));
  }
  return trajectory;
}

Trajectory ReadKittiTrajectory(const std::filesystem::path& path) {
  Trajectory trajectory;
  for (const ParsedLine& line : ParseNumericLines(path, 12, 12, false, false, 12)) {
    Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) pose(r, c) = line.values[static_cast<size_t>(4 * r + c)];
    }
    trajectory.world_from_cam.push_back(pose);
  }
  return trajectory;
}

Trajectory ReadEurocTrajectory(const std::filesystem::path& path) {
  Trajectory trajectory;
  for (const ParsedLine& line :
       ParseNumericLines(path, 8, std::numeric_limits<size_t>::max(), true, true, 8)) {
    const auto& v = line.values;
    trajectory.timestamps_s.push_back(v[0] / 1e9);
    trajectory.world_from_cam.push_back(
        PoseFromQuaternion(path, line.line_number, Eigen::Vector3d(v[1], v[2], v[3]),
                           QuaternionFromWxyz(v[4], v[5], v[6], v[7])));
  }
  return trajectory;
}

Trajectory ReadTrajectory(const std::filesystem::path& path, TrajectoryFormat format) {
  switch (format) {
    case TrajectoryFormat::kTum:
      return ReadTumTrajectory(path);
    case TrajectoryFormat::kKitti:
      return ReadKittiTrajectory(path);
    case TrajectoryFormat::kEuroc:
      return ReadEurocTrajectory(path);
  }
  SCAL3R_THROW() << "unsupported trajectory format";
}

std::string FormatDouble(double value) {
  char buffer[64];
  const auto result = std::to_chars(buffer, buffer + sizeof(buffer), value);
  SCAL3R_CHECK(result.ec == std::errc()) << "to_chars failed";
  return std::string(buffer, result.ptr);
}

std::string FormatTumLine(double timestamp_s, const Eigen::Matrix4d& pose) {
  Eigen::Quaterniond q(Eigen::Matrix3d(pose.topLeftCorner<3, 3>()));
  q.normalize();
  const double values[8] = {timestamp_s, pose(0, 3), pose(1, 3), pose(2, 3), q.x(), q.y(), q.z(), q.w()};
  std::string line;
  for (int k = 0; k < 8; ++k) {
    if (k > 0) line.push_back(' ');
    AppendDouble(&line, values[k]);
  }
  line.push_back('\n');
  return line;
}

std::string FormatTumTrajectory(const Trajectory& trajectory) {
  SCAL3R_THROW_CHECK(trajectory.timestamps_s.size() == trajectory.size())
      << "TUM output needs one timestamp per pose (got " << trajectory.timestamps_s.size()
      << " timestamps for " << trajectory.size() << " poses)";
  std::string out;
  out.reserve(trajectory.size() * 160);
  for (size_t i = 0; i < trajectory.size(); ++i) {
    out += FormatTumLine(trajectory.timestamps_s[i], trajectory.world_from_cam[i]);
  }
  return out;
}

std::string FormatKittiTrajectory(const Trajectory& trajectory) {
  std::string out;
  out.reserve(trajectory.size() * 240);
  for (const Eigen::Matrix4d& pose : trajectory.world_from_cam) {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) {
        if (r > 0 || c > 0) out.push_back(' ');
        AppendDouble(&out, pose(r, c));
      }
    }
    out.push_back('\n');
  }
  return out;
}

void WriteTumTrajectory(const std::filesystem::path& path, const Trajectory& trajectory) {
  WriteFileAtomically(path, FormatTumTrajectory(trajectory));
}

void WriteKittiTrajectory(const std::filesystem::path& path, const Trajectory& trajectory) {
  WriteFileAtomically(path, FormatKittiTrajectory(trajectory));
}

}  // namespace scal3r
