#include "scal3r/io/camera_intrinsics.h"

#include <algorithm>
#include <cmath>

#include <yaml-cpp/yaml.h>

#include "scal3r/util/logging.h"

namespace scal3r {

double EstimateFocalWeiszfeld(const float* points_xyz, int width, int height, double cx, double cy, int iterations) {
  SCAL3R_THROW_CHECK(width > 0 && height > 0) << "focal estimate of an empty point map";
  const size_t n = static_cast<size_t>(width) * static_cast<size_t>(height);
  std::vector<double> ux(n), uy(n), px(n), py(n);  // (x, y) / z and the centred pixel
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const size_t i = static_cast<size_t>(v) * width + u;
      const double z = points_xyz[3 * i + 2];
      double a = points_xyz[3 * i] / z, b = points_xyz[3 * i + 1] / z;
      if (!std::isfinite(a)) a = 0;
      if (!std::isfinite(b)) b = 0;
      ux[i] = a;
      uy[i] = b;
      px[i] = u - cx;
      py[i] = v - cy;
    }
  }
  // The reference divides means; sums give the same ratio.
  double dot_xy_px = 0, dot_xy_xy = 0;
  for (size_t i = 0; i < n; ++i) {
    dot_xy_px += ux[i] * px[i] + uy[i] * py[i];
    dot_xy_xy += ux[i] * ux[i] + uy[i] * uy[i];
  }
  double focal = dot_xy_xy > 0 ? dot_xy_px / dot_xy_xy : 0.0;
  for (int it = 0; it < iterations; ++it) {
    double num = 0, den = 0;
    for (size_t i = 0; i < n; ++i) {
      const double dis = std::hypot(px[i] - focal * ux[i], py[i] - focal * uy[i]);
      const double w = 1.0 / std::max(dis, 1e-8);
      num += w * (ux[i] * px[i] + uy[i] * py[i]);
      den += w * (ux[i] * ux[i] + uy[i] * uy[i]);
    }
    if (!(den > 0)) break;
    focal = num / den;
  }
  return std::isfinite(focal) ? std::max(focal, 0.0) : 0.0;
}

PinholeIntrinsics EstimateIntrinsicsFromPoints(const float* points_xyz, int width, int height, bool* fallback) {
  PinholeIntrinsics k;
  k.cx = width / 2;
  k.cy = height / 2;
  k.fx = k.fy = EstimateFocalWeiszfeld(points_xyz, width, height, k.cx, k.cy);
  const bool degenerate = !(k.fx > 0);
  if (degenerate) k.fx = k.fy = std::max(width, height) / (2.0 * std::tan(M_PI / 6.0));
  if (fallback != nullptr) *fallback = degenerate;
  return k;
}

namespace {

// The network input -> original frame map per axis, original = scale * network + offset (OpenCV
// pixels): through the pixel corners (OpenCV + 0.5), network -> crop box (a crop, or a crop then
// a resize) -> resized frame -> original frame.
struct NetworkToOriginalMap {
  Eigen::Vector2d scale, offset;
};

NetworkToOriginalMap MapOfPreprocessing(const PreprocessedImage& pre, int original_width, int original_height) {
  SCAL3R_THROW_CHECK(pre.image.width > 0 && pre.resized_width > 0 && original_width > 0 && original_height > 0)
      << "intrinsics rescale without the preprocessing's sizes";
  const double box_x = static_cast<double>(pre.crop_right - pre.crop_left) / pre.image.width;
  const double box_y = static_cast<double>(pre.crop_bottom - pre.crop_top) / pre.image.height;
  const double res_x = static_cast<double>(original_width) / pre.resized_width;
  const double res_y = static_cast<double>(original_height) / pre.resized_height;
  NetworkToOriginalMap m;
  m.scale = {box_x * res_x, box_y * res_y};
  m.offset = {(0.5 * box_x + pre.crop_left) * res_x - 0.5, (0.5 * box_y + pre.crop_top) * res_y - 0.5};
  return m;
}

}  // namespace

PinholeIntrinsics NetworkToOriginalIntrinsics(const PinholeIntrinsics& network, const PreprocessedImage& pre,
                                              int original_width, int original_height) {
  const NetworkToOriginalMap m = MapOfPreprocessing(pre, original_width, original_height);
  PinholeIntrinsics k;
  k.fx = network.fx * m.scale.x();
  k.fy = network.fy * m.scale.y();
  k.cx = network.cx * m.scale.x() + m.offset.x();
  k.cy = network.cy * m.scale.y() + m.offset.y();
  return k;
}

Eigen::Vector2d NetworkToOriginalPixel(const Eigen::Vector2d& network, const PreprocessedImage& pre,
                                       int original_width, int original_height) {
  const NetworkToOriginalMap m = MapOfPreprocessing(pre, original_width, original_height);
  return network.cwiseProduct(m.scale) + m.offset;
}

CameraCalibration ReadCameraCalibration(const std::filesystem::path& path) {
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(path)) << path.string() << ": calibration file not found";
  YAML::Node root;
  try {
    root = YAML::LoadFile(path.string());
  } catch (const YAML::Exception& e) {
    SCAL3R_THROW_CHECK(false) << path.string() << ": not valid YAML (" << e.what() << ")";
  }
  SCAL3R_THROW_CHECK(root.IsMap()) << path.string() << ": expected a map with width, height, calibration";
  CameraCalibration c;
  auto read_int = [&](const char* key) {
    const YAML::Node node = root[key];
    SCAL3R_THROW_CHECK(node && node.IsScalar()) << path.string() << ": missing '" << key << "'";
    int value = 0;
    try {
      value = node.as<int>();
    } catch (const YAML::Exception&) {
      SCAL3R_THROW_CHECK(false) << path.string() << ": '" << key << "' is not an integer (" << node.Scalar() << ")";
    }
    SCAL3R_THROW_CHECK(value > 0) << path.string() << ": '" << key << "' must be positive (got " << value << ")";
    return value;
  };
  c.width = read_int("width");
  c.height = read_int("height");
  const YAML::Node list = root["calibration"];
  SCAL3R_THROW_CHECK(list && list.IsSequence()) << path.string() << ": missing 'calibration' list [fx, fy, cx, cy]";
  SCAL3R_THROW_CHECK(list.size() == 4 || list.size() == 8)
      << path.string() << ": 'calibration' must hold 4 numbers [fx, fy, cx, cy] or 8 (with k1, k2, p1, p2), got "
      << list.size();
  std::vector<double> values;
  for (size_t i = 0; i < list.size(); ++i) {
    double v = 0;
    try {
      v = list[i].as<double>();
    } catch (const YAML::Exception&) {
      SCAL3R_THROW_CHECK(false) << path.string() << ": 'calibration' entry " << i << " is not a number";
    }
    SCAL3R_THROW_CHECK(std::isfinite(v)) << path.string() << ": 'calibration' entry " << i << " is not finite";
    values.push_back(v);
  }
  c.intrinsics = {values[0], values[1], values[2], values[3]};
  SCAL3R_THROW_CHECK(c.intrinsics.fx > 0 && c.intrinsics.fy > 0)
      << path.string() << ": 'calibration' focal lengths must be positive (fx " << values[0] << ", fy " << values[1]
      << ")";
  c.distortion.assign(values.begin() + 4, values.end());
  return c;
}

}  // namespace scal3r
