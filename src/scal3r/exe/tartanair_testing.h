// A TartanAir sequence (original layout: image_left/, depth_left/, pose_left.txt) with known
// geometry, for the training CLI tests.
#pragma once

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/io/npy.h"

namespace scal3r {
namespace testing {

// A camera 1.6 m above a textured ground plane (NED: z down), moving forward 0.4 m per frame with
// a little sway and yaw, pitched down by 10 degrees; 640 x 480 with TartanAir's intrinsics.
inline void WriteTartanAirSequence(const std::filesystem::path& dir, int frames) {
  std::filesystem::create_directories(dir / "image_left");
  std::filesystem::create_directories(dir / "depth_left");
  std::ofstream poses(dir / "pose_left.txt");
  const int W = 640, H = 480;
  for (int i = 0; i < frames; ++i) {
    const Eigen::Vector3d c(0.4 * i, 0.1 * std::sin(0.7 * i), -1.6);
    const Eigen::Quaterniond q = Eigen::AngleAxisd(0.05 * std::sin(0.5 * i), Eigen::Vector3d::UnitZ()) *
                                 Eigen::AngleAxisd(-10.0 * M_PI / 180.0, Eigen::Vector3d::UnitY());
    poses << c.x() << " " << c.y() << " " << c.z() << " " << q.x() << " " << q.y() << " " << q.z() << " " << q.w() << "\n";
    const Eigen::Matrix3d R = q.toRotationMatrix();
    cv::Mat image(H, W, CV_8UC3);
    std::vector<float> depth(static_cast<size_t>(W) * H);
    for (int v = 0; v < H; ++v) {
      for (int u = 0; u < W; ++u) {
        const Eigen::Vector3d cam((u - 320.0) / 320.0, (v - 240.0) / 320.0, 1.0);  // OpenCV ray, z = 1
        const Eigen::Vector3d ray = R * Eigen::Vector3d(cam.z(), cam.x(), cam.y());  // body x fwd, y right, z down
        double d = 10000.0;
        cv::Vec3b colour(235, 190, 140);  // sky (BGR)
        if (ray.z() > 1e-3) {
          d = (0.0 - c.z()) / ray.z();
          if (d < 1000.0) {
            const Eigen::Vector3d p = c + d * ray;
            colour = cv::Vec3b(static_cast<uint8_t>(128 + 100 * std::sin(p.x() * 2.1)),
                               static_cast<uint8_t>(128 + 100 * std::sin(p.y() * 3.3 + p.x())),
                               static_cast<uint8_t>(128 + 90 * std::cos(p.x() * 0.7 - p.y() * 1.9)));
          } else {
            d = 10000.0;
          }
        }
        depth[static_cast<size_t>(v) * W + u] = static_cast<float>(d);
        image.at<cv::Vec3b>(v, u) = colour;
      }
    }
    char stem[16];
    std::snprintf(stem, sizeof(stem), "%06d", i);
    cv::imwrite((dir / "image_left" / (std::string(stem) + "_left.png")).string(), image);
    WriteNpy(dir / "depth_left" / (std::string(stem) + "_left_depth.npy"), {H, W}, depth);
  }
}

}  // namespace testing
}  // namespace scal3r
