#include "scal3r/export/run_export.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "scal3r/io/image_preprocess.h"
#include "scal3r/io/ply_writer.h"
#include "scal3r/io/run_cameras.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

struct RunData {
  Trajectory trajectory;
  RunCameras cameras;
  std::vector<size_t> selected;  // frames exported
};

RunData ReadRun(const ExportOptions& o) {
  SCAL3R_THROW_CHECK(std::filesystem::is_directory(o.run_dir)) << o.run_dir.string() << ": run folder not found";
  const auto trajectory_path = o.run_dir / "trajectory.tum";
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(trajectory_path))
      << trajectory_path.string() << ": not found (not a scal3r run folder?)";
  RunData d;
  d.trajectory = ReadTumTrajectory(trajectory_path);
  d.cameras = ReadRunCameras(o.run_dir / "cameras.json");
  SCAL3R_THROW_CHECK(d.trajectory.size() == d.cameras.frames.size())
      << trajectory_path.string() << ": " << d.trajectory.size() << " poses, but cameras.json lists "
      << d.cameras.frames.size() << " frames (files of different runs?)";
  for (size_t i = 0; i < d.trajectory.size(); ++i) {
    const double a = d.trajectory.timestamps_s[i], b = d.cameras.frames[i].timestamp;
    SCAL3R_THROW_CHECK(std::abs(a - b) <= 1e-6 * std::max(1.0, std::abs(b)))
        << trajectory_path.string() << ": pose " << i << " has timestamp " << a << ", cameras.json " << b
        << " (files of different runs?)";
    if (!o.keyframes_only || d.cameras.frames[i].keyframe) d.selected.push_back(i);
  }
  SCAL3R_THROW_CHECK(!d.selected.empty()) << o.run_dir.string() << ": no frames to export";
  return d;
}

// The frames of the selection exist in `images` and have the size the run saw.
void CheckImages(const ExportOptions& o, const RunData& d) {
  SCAL3R_THROW_CHECK(std::filesystem::is_directory(o.images)) << o.images.string() << ": frames folder not found";
  for (const size_t i : d.selected) {
    const RunFrameCamera& f = d.cameras.frames[i];
    const auto path = o.images / f.name;
    SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(path))
        << path.string() << ": frame " << f.index << " of the run is missing from " << o.images.string();
    const RgbImage image = ReadImageRgb(path);
    SCAL3R_THROW_CHECK(image.width == f.width && image.height == f.height)
        << path.string() << ": " << image.width << "x" << image.height << ", but the run read it as " << f.width << "x"
        << f.height << " (another frames folder?)";
  }
}

// Where a point of the export was seen: a row of the run (trajectory / cameras.json) and the
// pixel there (OpenCV pixels of the original frame).
struct PointSource {
  int32_t row = -1;
  float u = 0.0f, v = 0.0f;
};

// Mean position and colour per voxel, in order of first occurrence; `sources` (optional) gets
// each output point's sources, one per row (the first point of the voxel seen there).
std::vector<ColoredPoint> VoxelDownsample(const std::vector<ColoredPoint>& points, double voxel,
                                          std::vector<std::vector<PointSource>>* sources = nullptr) {
  if (voxel <= 0) {
    if (sources != nullptr) {
      sources->assign(points.size(), {});
      for (size_t i = 0; i < points.size(); ++i) {
        if (points[i].frame >= 0) (*sources)[i].push_back({points[i].frame, points[i].u, points[i].v});
      }
    }
    return points;
  }
  struct Cell {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Vector3d rgb = Eigen::Vector3d::Zero();
    int64_t n = 0;
    std::vector<PointSource> seen;
  };
  std::unordered_map<uint64_t, size_t> index;
  std::vector<Cell> cells;
  for (const ColoredPoint& p : points) {
    if (!p.position.allFinite()) continue;
    const Eigen::Vector3d q = p.position.cast<double>() / voxel;
    const auto key = [](double v) { return static_cast<uint64_t>(static_cast<int64_t>(std::floor(v)) & 0x1fffff); };
    const uint64_t k = key(q.x()) | (key(q.y()) << 21) | (key(q.z()) << 42);
    auto [it, inserted] = index.emplace(k, cells.size());
    if (inserted) cells.emplace_back();
    Cell& c = cells[it->second];
    c.sum += p.position.cast<double>();
    c.rgb += Eigen::Vector3d(p.r, p.g, p.b);
    ++c.n;
    if (sources != nullptr && p.frame >= 0 &&
        std::none_of(c.seen.begin(), c.seen.end(), [&](const PointSource& s) { return s.row == p.frame; })) {
      c.seen.push_back({p.frame, p.u, p.v});
    }
  }
  std::vector<ColoredPoint> out;
  out.reserve(cells.size());
  if (sources != nullptr) sources->clear();
  for (Cell& c : cells) {
    ColoredPoint p;
    p.position = (c.sum / static_cast<double>(c.n)).cast<float>();
    const Eigen::Vector3d rgb = c.rgb / static_cast<double>(c.n);
    p.r = static_cast<uint8_t>(std::lround(rgb.x()));
    p.g = static_cast<uint8_t>(std::lround(rgb.y()));
    p.b = static_cast<uint8_t>(std::lround(rgb.z()));
    out.push_back(p);
    if (sources != nullptr) sources->push_back(std::move(c.seen));
  }
  return out;
}

double AutoVoxelSize(const std::vector<ColoredPoint>& points) {
  if (points.size() < 2) return 0;
  double diagonal2 = 0;
  for (int axis = 0; axis < 3; ++axis) {
    std::vector<float> v;
    v.reserve(points.size());
    for (const ColoredPoint& p : points) {
      if (std::isfinite(p.position[axis])) v.push_back(p.position[axis]);
    }
    if (v.size() < 2) return 0;
    std::sort(v.begin(), v.end());
    const double lo = v[static_cast<size_t>(0.01 * (v.size() - 1))], hi = v[static_cast<size_t>(0.99 * (v.size() - 1))];
    diagonal2 += (hi - lo) * (hi - lo);
  }
  return std::sqrt(diagonal2) / 512.0;
}

std::vector<ColoredPoint> ExportPoints(const ExportOptions& o, ExportSummary* summary,
                                      std::vector<std::vector<PointSource>>* sources = nullptr) {
  const std::vector<ColoredPoint> cloud = ReadPly(o.run_dir / "points.ply");
  const double voxel = o.voxel_size < 0 ? AutoVoxelSize(cloud) : o.voxel_size;
  if (summary != nullptr) summary->voxel_size = voxel;
  return VoxelDownsample(cloud, voxel, sources);
}

// The pixel (OpenCV) where `camera` (PINHOLE / OPENCV params in COLMAP's convention) sees the
// camera-frame point `p`; false behind the camera.
bool ProjectOpenCv(const ColmapCamera& camera, const Eigen::Vector3d& p, Eigen::Vector2d* pixel) {
  if (!(p.z() > 0)) return false;
  double x = p.x() / p.z(), y = p.y() / p.z();
  const std::vector<double>& k = camera.params;
  if (k.size() >= 8) {
    const double r2 = x * x + y * y, radial = 1 + k[4] * r2 + k[5] * r2 * r2;
    const double xd = x * radial + 2 * k[6] * x * y + k[7] * (r2 + 2 * x * x);
    const double yd = y * radial + k[6] * (r2 + 2 * y * y) + 2 * k[7] * x * y;
    x = xd;
    y = yd;
  }
  *pixel = {k[0] * x + k[2] - 0.5, k[1] * y + k[3] - 0.5};
  return true;
}

bool HasDistortion(const RunCameras& c) { return c.calibration && !c.calibration->distortion.empty(); }

// One camera's parameters in COLMAP's pixel convention.
std::vector<double> ColmapParams(const PinholeIntrinsics& k, const RunCameras& cameras) {
  std::vector<double> p = {k.fx, k.fy, k.cx + 0.5, k.cy + 0.5};
  if (HasDistortion(cameras)) {
    p.insert(p.end(), cameras.calibration->distortion.begin(), cameras.calibration->distortion.end());
  }
  return p;
}

// One camera for every image needs one image size.
void CheckSharedCameraSize(const RunFrameCamera& f, const RunFrameCamera& first) {
  SCAL3R_THROW_CHECK(f.width == first.width && f.height == first.height)
      << f.name << ": " << f.width << "x" << f.height << " differs from the first frame's " << first.width << "x"
      << first.height << " (use per-frame cameras)";
}

void PlaceImages(const ExportOptions& o, const RunData& d, const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir / "images");
  for (const size_t i : d.selected) {
    const auto& name = d.cameras.frames[i].name;
    const auto from = std::filesystem::absolute(o.images / name);
    if (o.symlink_images) {
      std::filesystem::create_symlink(from, dir / "images" / name);
    } else {
      std::filesystem::copy_file(from, dir / "images" / name, std::filesystem::copy_options::overwrite_existing);
    }
  }
}

nlohmann::ordered_json NerfstudioTransforms(const ExportOptions& o, const RunData& d) {
  const RunCameras& c = d.cameras;
  auto intrinsics_json = [&](const PinholeIntrinsics& k, int w, int h) {
    std::vector<double> dist(4, 0.0);
    if (HasDistortion(c)) dist = c.calibration->distortion;
    return nlohmann::ordered_json{{"fl_x", k.fx}, {"fl_y", k.fy}, {"cx", k.cx + 0.5}, {"cy", k.cy + 0.5},
                                  {"w", w},       {"h", h},       {"k1", dist[0]},    {"k2", dist[1]},
                                  {"p1", dist[2]}, {"p2", dist[3]}};
  };
  nlohmann::ordered_json j;
  j["camera_model"] = "OPENCV";
  const RunFrameCamera& first = c.frames[d.selected.front()];
  if (!o.per_frame_cameras) {
    for (const size_t i : d.selected) CheckSharedCameraSize(c.frames[i], first);
    const nlohmann::ordered_json shared = intrinsics_json(c.SharedIntrinsics(), first.width, first.height);
    for (const auto& item : shared.items()) j[item.key()] = item.value();
  }
  nlohmann::ordered_json frames = nlohmann::ordered_json::array();
  for (size_t n = 0; n < d.selected.size(); ++n) {
    const size_t i = d.selected[n];
    // OpenCV camera axes (x right, y down, z forward) -> OpenGL (x right, y up, z back).
    Eigen::Matrix4d c2w = d.trajectory.world_from_cam[i];
    c2w.col(1) *= -1.0;
    c2w.col(2) *= -1.0;
    nlohmann::ordered_json m = nlohmann::ordered_json::array();
    for (int r = 0; r < 4; ++r) m.push_back({c2w(r, 0), c2w(r, 1), c2w(r, 2), c2w(r, 3)});
    nlohmann::ordered_json f;
    f["file_path"] = "images/" + c.frames[i].name;
    f["transform_matrix"] = m;
    f["colmap_im_id"] = n + 1;
    if (o.per_frame_cameras) {
      const nlohmann::ordered_json own = intrinsics_json(c.FrameIntrinsics(i), c.frames[i].width, c.frames[i].height);
      for (const auto& item : own.items()) f[item.key()] = item.value();
    }
    frames.push_back(f);
  }
  j["frames"] = frames;
  j["ply_file_path"] = "points3D.ply";
  return j;
}

}  // namespace

ExportFormat ExportFormatFromString(const std::string& name) {
  if (name == "colmap") return ExportFormat::kColmap;
  if (name == "nerfstudio") return ExportFormat::kNerfstudio;
  SCAL3R_THROW_CHECK(false) << "unknown export format '" << name << "' (colmap, nerfstudio)";
  return ExportFormat::kColmap;
}

std::string ToString(ExportFormat format) { return format == ExportFormat::kColmap ? "colmap" : "nerfstudio"; }

bool ExportOptions::Check() const {
  if (run_dir.empty() || images.empty() || out.empty()) {
    spdlog::error("ExportOptions: run_dir, images and out must be set");
    return false;
  }
  if (!std::isfinite(voxel_size)) {
    spdlog::error("ExportOptions: voxel_size must be finite");
    return false;
  }
  return true;
}

namespace {

// The COLMAP model of a run already read (ReadRun).
ColmapModel BuildColmapModel(const ExportOptions& o, const RunData& d, ExportSummary* summary) {
  ColmapModel model;
  const RunCameras& c = d.cameras;
  const std::string camera_model = HasDistortion(c) ? "OPENCV" : "PINHOLE";
  for (size_t n = 0; n < d.selected.size(); ++n) {
    const size_t i = d.selected[n];
    const RunFrameCamera& f = c.frames[i];
    const uint32_t camera_id = o.per_frame_cameras ? static_cast<uint32_t>(n + 1) : 1;
    if (o.per_frame_cameras || n == 0) {
      const PinholeIntrinsics k = o.per_frame_cameras ? c.FrameIntrinsics(i) : c.SharedIntrinsics();
      model.cameras[camera_id] = {camera_id, camera_model, static_cast<uint64_t>(f.width),
                                  static_cast<uint64_t>(f.height), ColmapParams(k, c)};
    } else {
      CheckSharedCameraSize(f, c.frames[d.selected.front()]);
    }
    const Eigen::Matrix4d& world_from_cam = d.trajectory.world_from_cam[i];
    const Eigen::Matrix3d R = world_from_cam.topLeftCorner<3, 3>().transpose();
    Eigen::Quaterniond q(R);
    q.normalize();
    if (q.w() < 0) q.coeffs() *= -1.0;
    ColmapImage im;
    im.id = static_cast<uint32_t>(n + 1);
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = -R * world_from_cam.topRightCorner<3, 1>();
    im.camera_id = camera_id;
    im.name = f.name;
    model.images[im.id] = im;
  }
  // Tracks: each point's sources among the exported images, as 2-D points of those images
  // (COLMAP pixels: +0.5), and its mean reprojection error through them (-1 without a track).
  std::unordered_map<int32_t, uint32_t> image_of_row;
  for (size_t n = 0; n < d.selected.size(); ++n) image_of_row[static_cast<int32_t>(d.selected[n])] = n + 1;
  std::vector<std::vector<PointSource>> sources;
  const std::vector<ColoredPoint> points = ExportPoints(o, summary, &sources);
  int64_t observations = 0;
  double error_sum = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    ColmapPoint3D p;
    p.id = i + 1;
    p.xyz = points[i].position.cast<double>();
    p.r = points[i].r;
    p.g = points[i].g;
    p.b = points[i].b;
    double error = 0;
    for (const PointSource& s : sources[i]) {
      const auto it = image_of_row.find(s.row);
      if (it == image_of_row.end()) continue;
      ColmapImage& im = model.images.at(it->second);
      // The voxel's point behind that camera (a voxel mean, or a model's bad depth): not an
      // observation COLMAP could use.
      const Eigen::Matrix4d& world_from_cam = d.trajectory.world_from_cam[static_cast<size_t>(s.row)];
      const Eigen::Vector3d in_cam =
          world_from_cam.topLeftCorner<3, 3>().transpose() * (p.xyz - world_from_cam.topRightCorner<3, 1>());
      Eigen::Vector2d seen;
      if (!ProjectOpenCv(model.cameras.at(im.camera_id), in_cam, &seen) || !seen.allFinite()) continue;
      error += (seen - Eigen::Vector2d(s.u, s.v)).norm();
      p.track.push_back({im.id, static_cast<uint32_t>(im.points2d.size())});
      im.points2d.emplace_back(s.u + 0.5, s.v + 0.5);
      im.point3d_ids.push_back(static_cast<int64_t>(p.id));
    }
    p.error = p.track.empty() ? -1.0 : error / static_cast<double>(p.track.size());
    observations += static_cast<int64_t>(p.track.size());
    error_sum += error;
    model.points[p.id] = p;
  }
  if (summary != nullptr) {
    summary->images = static_cast<int64_t>(model.images.size());
    summary->cameras = static_cast<int64_t>(model.cameras.size());
    summary->points = static_cast<int64_t>(model.points.size());
    summary->observations = observations;
    summary->mean_reprojection_error = observations > 0 ? error_sum / static_cast<double>(observations) : 0.0;
  }
  return model;
}

// Whether `inner` is `outer` or lies below it.
bool IsWithin(const std::filesystem::path& inner, const std::filesystem::path& outer) {
  const auto a = std::filesystem::weakly_canonical(std::filesystem::absolute(inner));
  const auto b = std::filesystem::weakly_canonical(std::filesystem::absolute(outer));
  auto ia = a.begin();
  for (auto ib = b.begin(); ib != b.end(); ++ib, ++ia) {
    if (ia == a.end() || *ia != *ib) return false;
  }
  return true;
}

}  // namespace

ColmapModel BuildColmapModel(const ExportOptions& o, ExportSummary* summary) {
  return BuildColmapModel(o, ReadRun(o), summary);
}

ExportSummary ExportRun(const ExportOptions& o) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid ExportOptions";
  // The output folder is replaced as a whole: it must not hold the run or the frames.
  SCAL3R_THROW_CHECK(!IsWithin(o.run_dir, o.out) && !IsWithin(o.images, o.out))
      << o.out.string() << ": the export folder would contain the run folder or the frames; choose another --out";
  if (std::filesystem::exists(o.out) && !o.overwrite) {
    SCAL3R_THROW_CHECK(std::filesystem::is_directory(o.out) && std::filesystem::is_empty(o.out))
        << o.out.string() << ": exists and is not empty (pass --overwrite to replace it)";
  }
  const RunData d = ReadRun(o);
  CheckImages(o, d);
  const std::filesystem::path staging = o.out.string() + ".partial";
  std::filesystem::remove_all(staging);
  ExportSummary summary;
  try {
    PlaceImages(o, d, staging);
    if (o.format == ExportFormat::kColmap) {
      const ColmapModel model = BuildColmapModel(o, d, &summary);
      WriteColmapText(model, staging / "sparse" / "0");
      WriteColmapBinary(model, staging / "sparse" / "0");
    } else {
      const std::vector<ColoredPoint> points = ExportPoints(o, &summary);
      WritePly(staging / "points3D.ply", points);
      WriteFileAtomically(staging / "transforms.json", NerfstudioTransforms(o, d).dump(2) + "\n");
      summary.images = static_cast<int64_t>(d.selected.size());
      summary.cameras = o.per_frame_cameras ? summary.images : 1;
      summary.points = static_cast<int64_t>(points.size());
    }
  } catch (...) {
    std::filesystem::remove_all(staging);
    throw;
  }
  std::filesystem::remove_all(o.out);
  std::filesystem::rename(staging, o.out);
  return summary;
}

}  // namespace scal3r
