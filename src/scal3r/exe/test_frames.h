// Generated frames for the CLI tests that run `scal3r run` on image folders (OpenCV).
#pragma once

#include <cmath>
#include <cstdio>
#include <filesystem>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace scal3r {
namespace testing {

// Frame i of a smooth moving pattern, w x h, BGR.
inline cv::Mat TestFrame(int i, int w = 96, int h = 64) {
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>((x * 3 + i * 5) % 256),
                                        static_cast<uint8_t>((y * 4 + i * 3) % 256),
                                        static_cast<uint8_t>(128 + 100 * std::sin((x + y + i * 4) / 9.0)));
    }
  }
  return m;
}

// Frames 0000.png .. of n TestFrames in `folder` (created).
inline std::filesystem::path WriteTestFrames(const std::filesystem::path& folder, int n, int w = 96, int h = 64) {
  std::filesystem::create_directories(folder);
  for (int i = 0; i < n; ++i) {
    char file[32];
    std::snprintf(file, sizeof(file), "%04d.png", i);
    cv::imwrite((folder / file).string(), TestFrame(i, w, h));
  }
  return folder;
}

}  // namespace testing
}  // namespace scal3r
