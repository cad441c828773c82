#include "scal3r/io/camera_intrinsics.h"

#include <cmath>
#include <fstream>
#include <random>

#include <Eigen/Core>
#include <gtest/gtest.h>

#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

// A point map of a pinhole camera (focal f, principal point (cx, cy)) seeing random depths.
std::vector<float> PinholePoints(int width, int height, double f, double cx, double cy, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> depth(0.5, 8.0);
  std::vector<float> xyz(static_cast<size_t>(width) * height * 3);
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const double z = depth(rng);
      const size_t i = static_cast<size_t>(v) * width + u;
      xyz[3 * i] = static_cast<float>((u - cx) / f * z);
      xyz[3 * i + 1] = static_cast<float>((v - cy) / f * z);
      xyz[3 * i + 2] = static_cast<float>(z);
    }
  }
  return xyz;
}

TEST(CameraIntrinsics, WeiszfeldRecoversThePinholeFocalAtTheReferencePrincipalPoint) {
  const int w = 128, h = 96;
  const std::vector<float> xyz = PinholePoints(w, h, 111.0, w / 2, h / 2, 1);
  const PinholeIntrinsics k = EstimateIntrinsicsFromPoints(xyz.data(), w, h);
  EXPECT_EQ(k.cx, 64.0);
  EXPECT_EQ(k.cy, 48.0);
  EXPECT_NEAR(k.fx, 111.0, 1e-3);
  EXPECT_EQ(k.fx, k.fy);
  // Odd sizes: the principal point is (W // 2, H // 2), as the reference's post-processing.
  const std::vector<float> odd = PinholePoints(51, 37, 40.0, 25, 18, 2);
  const PinholeIntrinsics ko = EstimateIntrinsicsFromPoints(odd.data(), 51, 37);
  EXPECT_EQ(ko.cx, 25.0);
  EXPECT_EQ(ko.cy, 18.0);
  EXPECT_NEAR(ko.fx, 40.0, 1e-3);
  // A mirrored point map (negative focal, as an untrained model gives): the 60-degree focal, flagged.
  std::vector<float> behind = xyz;
  for (size_t i = 0; i < behind.size(); i += 3) behind[i] = -behind[i];
  bool fallback = false;
  const PinholeIntrinsics kb = EstimateIntrinsicsFromPoints(behind.data(), w, h, &fallback);
  EXPECT_TRUE(fallback);
  EXPECT_NEAR(kb.fx, 128 / (2 * std::tan(M_PI / 6)), 1e-9);
  EstimateIntrinsicsFromPoints(xyz.data(), w, h, &fallback);
  EXPECT_FALSE(fallback);
}

TEST(CameraIntrinsics, WeiszfeldIsRobustToOutliersWhereTheL2StartIsNot) {
  const int w = 64, h = 48;
  std::vector<float> xyz = PinholePoints(w, h, 60.0, 32, 24, 3);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> ray(-0.6, 0.6);
  for (size_t i = 0; i < xyz.size() / 3; i += 5) {  // every 5th pixel: a point on a random ray
    xyz[3 * i] = static_cast<float>(ray(rng) * xyz[3 * i + 2]);
    xyz[3 * i + 1] = static_cast<float>(ray(rng) * xyz[3 * i + 2]);
  }
  // Zero depth gives non-finite rays: counted as 0, as the reference's nan_to_num.
  xyz[2] = 0.0f;
  const double l2 = EstimateFocalWeiszfeld(xyz.data(), w, h, 32, 24, 0);
  const double robust = EstimateFocalWeiszfeld(xyz.data(), w, h, 32, 24, 10);
  EXPECT_NEAR(robust, 60.0, 1.0);
  EXPECT_GT(std::abs(l2 - 60.0), 3 * std::abs(robust - 60.0)) << "the outliers should move the closed-form start";
}

// The position of a bright dot (sub-pixel centroid above the background) in an image.
Eigen::Vector2d DotCentroid(const RgbImage& image, int background) {
  double sx = 0, sy = 0, s = 0;
  for (int y = 0; y < image.height; ++y) {
    for (int x = 0; x < image.width; ++x) {
      const double v = image.at(x, y, 0) - background;  // the kernels' negative lobes count too
      sx += v * x;
      sy += v * y;
      s += v;
    }
  }
  return {sx / s, sy / s};
}

// A ray through original pixel (x0, y0) lands at the dot's network position; the network
// intrinsics mapped back must send it to (x0, y0) again, for each preprocessing.
TEST(CameraIntrinsics, NetworkIntrinsicsMapBackToTheOriginalFrameThroughResizeAndCrop) {
  const int W = 640, H = 400, background = 100;
  for (const auto& [x0, y0] : std::vector<std::pair<int, int>>{{100, 80}, {500, 300}, {320, 200}, {37, 351}}) {
    RgbImage image;
    image.width = W;
    image.height = H;
    image.pixels.assign(static_cast<size_t>(W) * H * 3, static_cast<uint8_t>(background));
    for (int dy = -2; dy <= 2; ++dy) {
      for (int dx = -2; dx <= 2; ++dx) {
        for (int c = 0; c < 3; ++c) {
          image.pixels[(static_cast<size_t>(y0 + dy) * W + (x0 + dx)) * 3 + c] = 200;
        }
      }
    }
    const std::vector<std::pair<std::string, PreprocessedImage>> variants = {
        {"cut3r 512", PreprocessLikeCut3r(image, 512)},
        {"cut3r 224", PreprocessLikeCut3r(image, 224)},
        {"fixed 128x96", PreprocessToSize(image, 128, 96)},
        {"stream3r resize", PreprocessLikeStream3r(image, 518, false)},
        {"stream3r crop", PreprocessLikeStream3r(image, 518, true)}};
    for (const auto& [name, pre] : variants) {
      const Eigen::Vector2d dot = DotCentroid(pre.image, background);
      if (!std::isfinite(dot.x())) continue;  // cropped away
      const PinholeIntrinsics net{0.9 * pre.image.width, 0.9 * pre.image.width, pre.image.width / 2.0,
                                  pre.image.height / 2.0};
      const PinholeIntrinsics k = NetworkToOriginalIntrinsics(net, pre, W, H);
      const double ray_x = (dot.x() - net.cx) / net.fx, ray_y = (dot.y() - net.cy) / net.fy;
      // 0.1 network pixels (a half-pixel convention slip would be 0.5).
      const double tol = 0.1 * W / pre.image.width * (pre.crop_right - pre.crop_left) / pre.resized_width;
      EXPECT_NEAR(k.fx * ray_x + k.cx, x0, tol) << name << " dot at " << x0 << ", " << y0;
      EXPECT_NEAR(k.fy * ray_y + k.cy, y0, tol) << name << " dot at " << x0 << ", " << y0;
      // The dot's network pixel maps to where it was drawn (what points.ply records).
      const Eigen::Vector2d at = NetworkToOriginalPixel(dot, pre, W, H);
      EXPECT_NEAR(at.x(), x0, tol) << name;
      EXPECT_NEAR(at.y(), y0, tol) << name;
    }
  }
}

std::filesystem::path WriteText(const std::filesystem::path& path, const std::string& text) {
  std::ofstream(path) << text;
  return path;
}

TEST(CameraIntrinsics, ReadsMast3rSlamCalibrationFilesAndNamesWhatIsWrong) {
  const auto dir = testing::MakeTempDir("calib");
  const CameraCalibration c = ReadCameraCalibration(
      WriteText(dir / "a.yaml", "width: 640\nheight: 480\n# fx fy cx cy\ncalibration: [535.4, 539.2, 320.1, 247.6]\n"));
  EXPECT_EQ(c.width, 640);
  EXPECT_EQ(c.height, 480);
  EXPECT_DOUBLE_EQ(c.intrinsics.fx, 535.4);
  EXPECT_DOUBLE_EQ(c.intrinsics.fy, 539.2);
  EXPECT_DOUBLE_EQ(c.intrinsics.cx, 320.1);
  EXPECT_DOUBLE_EQ(c.intrinsics.cy, 247.6);
  EXPECT_TRUE(c.distortion.empty());
  const CameraCalibration d = ReadCameraCalibration(
      WriteText(dir / "b.yaml", "width: 640\nheight: 480\ncalibration: [500, 500, 320, 240, 0.1, -0.2, 0.001, 0.002]\n"));
  EXPECT_EQ(d.distortion, (std::vector<double>{0.1, -0.2, 0.001, 0.002}));

  auto error_of = [&](const std::string& name, const std::string& text) {
    try {
      ReadCameraCalibration(WriteText(dir / name, text));
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(error_of("c.yaml", "height: 480\ncalibration: [1, 1, 1, 1]\n").find("missing 'width'"), std::string::npos);
  EXPECT_NE(error_of("d.yaml", "width: 640\nheight: 480\ncalibration: [1, 1, 1, 1, 1]\n").find("got 5"),
            std::string::npos);
  EXPECT_NE(error_of("e.yaml", "width: 640\nheight: 480\ncalibration: [1, x, 1, 1]\n").find("entry 1"),
            std::string::npos);
  EXPECT_NE(error_of("f.yaml", "width: 640\nheight: 480\ncalibration: [-5, 1, 1, 1]\n").find("positive"),
            std::string::npos);
  EXPECT_NE(error_of("g.yaml", "width: wide\nheight: 480\ncalibration: [1, 1, 1, 1]\n").find("'width' is not"),
            std::string::npos);
  EXPECT_NE(error_of("h.yaml", "width: [640\n").find("not valid YAML"), std::string::npos);
  EXPECT_NE(error_of("h.yaml", "width: [640\n").find("h.yaml"), std::string::npos);
  EXPECT_THROW(ReadCameraCalibration(dir / "missing.yaml"), Error);
}

}  // namespace
}  // namespace scal3r
