#include "scal3r/io/tartanair.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include "scal3r/io/npy.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace {

// Stems of the files in `dir` named <stem><suffix>, sorted.
std::vector<std::string> Stems(const std::filesystem::path& dir, const std::string& suffix) {
  std::vector<std::string> stems;
  if (!std::filesystem::is_directory(dir)) return stems;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (e.is_regular_file() && EndsWith(name, suffix)) stems.push_back(name.substr(0, name.size() - suffix.size()));
  }
  std::sort(stems.begin(), stems.end());
  return stems;
}

std::vector<float> ReadDepth(const std::filesystem::path& path, int width, int height) {
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(path)) << path.string() << ": depth map missing";
  NpyArray a = ReadNpy(path);
  SCAL3R_THROW_CHECK(a.shape.size() == 2 && a.shape[0] == height && a.shape[1] == width)
      << path.string() << ": depth map of shape (" << (a.shape.empty() ? 0 : a.shape[0]) << ", "
      << (a.shape.size() > 1 ? a.shape[1] : 0) << ") for a " << width << "x" << height << " image";
  return std::move(a.values);
}

}  // namespace

Eigen::Matrix4d TartanAirWorldFromCam(const double p[7]) {
  Eigen::Quaterniond q(p[6], p[3], p[4], p[5]);  // scipy from_quat([x, y, z, w]) normalises
  SCAL3R_THROW_CHECK(q.norm() > 0.0) << "zero quaternion in pose_left.txt";
  q.normalize();
  Eigen::Matrix4d ned = Eigen::Matrix4d::Identity();
  ned.topLeftCorner<3, 3>() = q.toRotationMatrix();
  ned.topRightCorner<3, 1>() = Eigen::Vector3d(p[0], p[1], p[2]);
  Eigen::Matrix4d P = Eigen::Matrix4d::Zero();
  P(1, 0) = 1.0;  // new x = old y
  P(2, 1) = 1.0;  // new y = old z
  P(0, 2) = 1.0;  // new z = old x
  P(3, 3) = 1.0;
  return ned * P;
}

TartanAirSequence TartanAirSequence::Open(const std::filesystem::path& dir) {
  TartanAirSequence s;
  s.dir_ = dir;
  if (std::filesystem::is_regular_file(dir / "pose_left.txt") && std::filesystem::is_directory(dir / "image_left")) {
    s.layout_ = TartanAirLayout::kRaw;
    s.stems_ = Stems(dir / "image_left", "_left.png");
    std::ifstream in(dir / "pose_left.txt");
    std::string line;
    int number = 0;
    while (std::getline(in, line)) {
      ++number;
      if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
      std::istringstream ss(line);
      double v[7];
      for (double& x : v) {
        SCAL3R_THROW_CHECK(static_cast<bool>(ss >> x)) << (dir / "pose_left.txt").string() << ":" << number
                                                       << ": expected 7 numbers (tx ty tz qx qy qz qw)";
      }
      s.raw_poses_.push_back(TartanAirWorldFromCam(v).cast<float>());
    }
    s.raw_intrinsics_ << 320.f, 0.f, 320.f, 0.f, 320.f, 240.f, 0.f, 0.f, 1.f;
    if (std::filesystem::is_regular_file(dir / "intrinsics.txt")) {
      std::ifstream k(dir / "intrinsics.txt");
      float fx = 0, fy = 0, cx = 0, cy = 0;
      SCAL3R_THROW_CHECK(static_cast<bool>(k >> fx >> fy >> cx >> cy >> s.raw_width_ >> s.raw_height_) && fx > 0 && fy > 0 &&
                         s.raw_width_ > 0 && s.raw_height_ > 0)
          << (dir / "intrinsics.txt").string() << ": expected 'fx fy cx cy width height' (positive focal lengths and size)";
      s.raw_intrinsics_ << fx, 0.f, cx, 0.f, fy, cy, 0.f, 0.f, 1.f;
    }
    SCAL3R_THROW_CHECK(s.raw_poses_.size() == s.stems_.size())
        << (dir / "pose_left.txt").string() << ": " << s.raw_poses_.size() << " poses for " << s.stems_.size()
        << " images in " << (dir / "image_left").string();
  } else {
    s.layout_ = TartanAirLayout::kProcessed;
    s.stems_ = Stems(dir, "_cam.npz");
    SCAL3R_THROW_CHECK(!s.stems_.empty()) << dir.string()
                                          << ": not a TartanAir sequence (no pose_left.txt + image_left/, no *_cam.npz)";
  }
  SCAL3R_THROW_CHECK(!s.stems_.empty()) << dir.string() << ": TartanAir sequence without frames";
  // Every frame's files exist (reading them waits until a sample needs them).
  for (const std::string& stem : s.stems_) {
    const std::vector<std::filesystem::path> files =
        s.layout_ == TartanAirLayout::kRaw
            ? std::vector<std::filesystem::path>{dir / "depth_left" / (stem + "_left_depth.npy")}
            : std::vector<std::filesystem::path>{dir / (stem + "_rgb.png"), dir / (stem + "_depth.npy")};
    for (const auto& f : files) SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(f)) << f.string() << ": missing";
  }
  return s;
}

TartanAirFrame TartanAirSequence::Load(int64_t i) const {
  SCAL3R_THROW_CHECK(i >= 0 && i < size()) << dir_.string() << ": frame " << i << " out of range (" << size() << " frames)";
  const std::string& stem = stems_[static_cast<size_t>(i)];
  TartanAirFrame f;
  if (layout_ == TartanAirLayout::kRaw) {
    f.image = ReadImageRgb(dir_ / "image_left" / (stem + "_left.png"));
    f.depth = ReadDepth(dir_ / "depth_left" / (stem + "_left_depth.npy"), f.image.width, f.image.height);
    f.intrinsics = raw_intrinsics_;
    SCAL3R_THROW_CHECK(raw_width_ == 0 || (f.image.width == raw_width_ && f.image.height == raw_height_))
        << (dir_ / "image_left" / (stem + "_left.png")).string() << ": " << f.image.width << "x" << f.image.height
        << ", but intrinsics.txt says " << raw_width_ << "x" << raw_height_;
    f.world_from_cam = raw_poses_[static_cast<size_t>(i)];
  } else {
    f.image = ReadImageRgb(dir_ / (stem + "_rgb.png"));
    f.depth = ReadDepth(dir_ / (stem + "_depth.npy"), f.image.width, f.image.height);
    const auto cam_path = dir_ / (stem + "_cam.npz");
    const auto cam = ReadNpz(cam_path);
    const auto K = cam.find("camera_intrinsics"), T = cam.find("camera_pose");
    SCAL3R_THROW_CHECK(K != cam.end() && K->second.values.size() == 9)
        << cam_path.string() << ": no 3x3 camera_intrinsics";
    SCAL3R_THROW_CHECK(T != cam.end() && T->second.values.size() == 16) << cam_path.string() << ": no 4x4 camera_pose";
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) f.intrinsics(r, c) = K->second.values[static_cast<size_t>(3 * r + c)];
    }
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) f.world_from_cam(r, c) = T->second.values[static_cast<size_t>(4 * r + c)];
    }
  }
  return f;
}

std::vector<TartanAirSequence> FindTartanAirSequences(const std::filesystem::path& root) {
  SCAL3R_THROW_CHECK(std::filesystem::is_directory(root)) << root.string() << ": not a folder";
  std::vector<std::filesystem::path> dirs = {root};
  for (const auto& e : std::filesystem::recursive_directory_iterator(root)) {
    if (e.is_directory()) dirs.push_back(e.path());
  }
  std::sort(dirs.begin(), dirs.end());
  std::vector<TartanAirSequence> out;
  for (const auto& d : dirs) {
    const bool raw = std::filesystem::is_regular_file(d / "pose_left.txt");
    const bool processed = !Stems(d, "_cam.npz").empty();
    if (raw || processed) out.push_back(TartanAirSequence::Open(d));
  }
  return out;
}

double MaskTartanAirDepth(std::vector<float>* depth) {
  std::vector<float>& d = *depth;
  for (float& z : d) {
    if (z >= 1000.f) z = -1.f;
  }
  for (float& z : d) {
    if (!std::isfinite(z)) z = 0.f;
  }
  std::vector<double> positive;
  for (const float z : d) {
    if (z > 0.f) positive.push_back(z);
  }
  if (positive.empty()) return 0.0;
  // np.percentile(..., 98), linear interpolation between the closest ranks.
  const double rank = 0.98 * static_cast<double>(positive.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(rank));
  std::nth_element(positive.begin(), positive.begin() + static_cast<long>(lo), positive.end());
  const double a = positive[lo];
  double b = a;
  if (lo + 1 < positive.size()) b = *std::min_element(positive.begin() + static_cast<long>(lo) + 1, positive.end());
  const double t = rank - static_cast<double>(lo);
  const double threshold = t >= 0.5 ? b - (b - a) * (1.0 - t) : a + (b - a) * t;
  for (float& z : d) {
    if (static_cast<double>(z) > threshold) z = 0.f;
  }
  return threshold;
}

namespace {

struct Working {
  RgbImage image;
  cv::Mat depth;  // CV_32F
  Eigen::Matrix3f K;
};

void CropWorking(Working* w, int l, int t, int r, int b) {
  w->image = Crop(w->image, l, t, r, b);
  w->depth = w->depth(cv::Rect(l, t, r - l, b - t)).clone();
  w->K(0, 2) -= static_cast<float>(l);
  w->K(1, 2) -= static_cast<float>(t);
}

// cropping.camera_matrix_of_crop (float32 intrinsics, as numpy computes them in place).
Eigen::Matrix3f CameraMatrixOfCrop(const Eigen::Matrix3f& K, double in_w, double in_h, double out_w, double out_h,
                                   double scaling) {
  const double off_x = 0.5 * (in_w * scaling - out_w), off_y = 0.5 * (in_h * scaling - out_h);
  Eigen::Matrix3f M = K;
  M(0, 2) += 0.5f;
  M(1, 2) += 0.5f;
  const float s = static_cast<float>(scaling);
  M.topRows<2>() *= s;
  M(0, 2) = static_cast<float>(M(0, 2) - off_x);
  M(1, 2) = static_cast<float>(M(1, 2) - off_y);
  M(0, 2) -= 0.5f;
  M(1, 2) -= 0.5f;
  return M;
}

}  // namespace

TrainView PrepareTrainView(const TartanAirFrame& frame, int width, int height, int extra_w, int extra_h) {
  SCAL3R_THROW_CHECK(width > 0 && height > 0) << "bad training resolution " << width << "x" << height;
  SCAL3R_THROW_CHECK(static_cast<size_t>(frame.image.width) * frame.image.height == frame.depth.size())
      << "depth map and image sizes differ";
  Working w;
  w.image = frame.image;
  w.depth = cv::Mat(frame.image.height, frame.image.width, CV_32F, const_cast<float*>(frame.depth.data())).clone();
  w.K = frame.intrinsics;
  // 1. The largest window centred on the (rounded) principal point.
  {
    const int W = w.image.width, H = w.image.height;
    const int cx = static_cast<int>(std::nearbyint(w.K(0, 2))), cy = static_cast<int>(std::nearbyint(w.K(1, 2)));
    const int mx = std::min(cx, W - cx), my = std::min(cy, H - cy);
    SCAL3R_THROW_CHECK(mx > W / 5.0 && my > H / 5.0) << "bad principal point (" << w.K(0, 2) << ", " << w.K(1, 2) << ")";
    CropWorking(&w, cx - mx, cy - my, cx + mx, cy + my);
  }
  // 2. Rescale so that the (augmented) target fits.
  {
    const double in_w = w.image.width, in_h = w.image.height;
    const double tw = width + extra_w, th = height + extra_h;
    const double scale = std::max(tw / in_w, th / in_h) + 1e-8;
    const int out_w = static_cast<int>(std::floor(in_w * scale)), out_h = static_cast<int>(std::floor(in_h * scale));
    w.image = ResizeLikePillow(w.image, out_w, out_h, scale < 1.0 ? PilFilter::kLanczos : PilFilter::kBicubic);
    cv::Mat resized;
    cv::resize(w.depth, resized, cv::Size(out_w, out_h), scale, scale, cv::INTER_NEAREST);
    w.depth = resized;
    w.K = CameraMatrixOfCrop(w.K, in_w, in_h, out_w, out_h, scale);
  }
  // 3. Crop the target around the principal point.
  {
    const Eigen::Matrix3f K2 = CameraMatrixOfCrop(w.K, w.image.width, w.image.height, width, height, 1.0);
    const int l = static_cast<int>(std::nearbyint(w.K(0, 2) - K2(0, 2)));
    const int t = static_cast<int>(std::nearbyint(w.K(1, 2) - K2(1, 2)));
    CropWorking(&w, l, t, l + width, t + height);
  }
  TrainView v;
  v.width = width;
  v.height = height;
  v.rgb = std::move(w.image.pixels);
  v.intrinsics = w.K;
  v.world_from_cam = frame.world_from_cam;
  const size_t n = static_cast<size_t>(width) * height;
  v.depth.assign(reinterpret_cast<const float*>(w.depth.data), reinterpret_cast<const float*>(w.depth.data) + n);
  v.pts3d.resize(3 * n);
  v.valid.resize(n);
  v.sky.resize(n);
  const float fu = v.intrinsics(0, 0), fv = v.intrinsics(1, 1), cu = v.intrinsics(0, 2), cv_ = v.intrinsics(1, 2);
  const Eigen::Matrix3f R = v.world_from_cam.topLeftCorner<3, 3>();
  const Eigen::Vector3f t = v.world_from_cam.topRightCorner<3, 1>();
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      const size_t i = static_cast<size_t>(y) * width + x;
      const float z = v.depth[i];
      // (u - cu) in float64 (numpy: int64 - float32), then float32.
      const float X[3] = {static_cast<float>((x - static_cast<double>(cu)) * z / fu),
                          static_cast<float>((y - static_cast<double>(cv_)) * z / fv), z};
      bool finite = true;
      for (int r = 0; r < 3; ++r) {
        const float p = R(r, 0) * X[0] + R(r, 1) * X[1] + R(r, 2) * X[2] + t(r);
        v.pts3d[3 * i + static_cast<size_t>(r)] = p;
        finite = finite && std::isfinite(p);
      }
      v.valid[i] = z > 0.f && finite;
      v.sky[i] = z < 0.f;
    }
  }
  return v;
}

}  // namespace scal3r
