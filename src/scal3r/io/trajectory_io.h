// Trajectory files: TUM, KITTI and EuRoC ground truth (also described in docs/formats.md).
//
// TUM      one pose per line, "timestamp tx ty tz qx qy qz qw", whitespace separated; timestamp in
//          seconds, quaternion in [x, y, z, w] order (normalised on read, as evo does).
// KITTI    one pose per line, 12 numbers: the top three rows of the 4x4 world_from_cam matrix,
//          row-major ("r00 r01 r02 tx r10 r11 r12 ty r20 r21 r22 tz"); no timestamps.
// EuRoC    the ground-truth CSV (state_groundtruth_estimate0/data.csv): comma separated,
//          "timestamp_ns, px, py, pz, qw, qx, qy, qz[, further columns ignored]", with a header row.
//          Timestamps are nanoseconds and are converted to seconds (value / 1e9, as evo).
//
// All readers skip blank lines and lines whose first non-blank character is '#'. Anything else that
// is not a complete, finite pose is an error naming file and line ("path:17: expected 12 numbers,
// got 11"). Writers print every double with the shortest text that reads back to the same double.
#pragma once

#include <filesystem>
#include <string>

#include "scal3r/io/trajectory.h"

namespace scal3r {

enum class TrajectoryFormat { kTum, kKitti, kEuroc };

// "tum", "kitti", "euroc" -> format. Throws scal3r::Error naming the value otherwise.
TrajectoryFormat TrajectoryFormatFromString(const std::string& name);
std::string ToString(TrajectoryFormat format);

Trajectory ReadTumTrajectory(const std::filesystem::path& path);
Trajectory ReadKittiTrajectory(const std::filesystem::path& path);
Trajectory ReadEurocTrajectory(const std::filesystem::path& path);
Trajectory ReadTrajectory(const std::filesystem::path& path, TrajectoryFormat format);

// TUM needs timestamps; the rotation is written as the normalised quaternion of the rotation block.
// Both writers replace `path` atomically (a failed write leaves an existing file untouched).
void WriteTumTrajectory(const std::filesystem::path& path, const Trajectory& trajectory);
void WriteKittiTrajectory(const std::filesystem::path& path, const Trajectory& trajectory);

// The TUM / KITTI text of a trajectory (what the writers write).
std::string FormatTumTrajectory(const Trajectory& trajectory);
std::string FormatKittiTrajectory(const Trajectory& trajectory);

// One TUM line "t tx ty tz qx qy qz qw\n" for a world_from_cam pose (normalised quaternion of the
// rotation block), as FormatTumTrajectory writes it.
std::string FormatTumLine(double timestamp_s, const Eigen::Matrix4d& world_from_cam);

// Shortest decimal text that parses back to exactly `value`.
std::string FormatDouble(double value);

}  // namespace scal3r
