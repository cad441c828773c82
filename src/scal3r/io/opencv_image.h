// io/'s sources only: OpenCV images to and from RgbImage (keeps OpenCV out of the public headers).
#pragma once

#include <algorithm>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "scal3r/io/image_preprocess.h"

namespace scal3r {

// A BGR image as OpenCV decodes it -> RgbImage.
inline RgbImage RgbImageFromBgr(const cv::Mat& bgr) {
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  RgbImage image;
  image.width = rgb.cols;
  image.height = rgb.rows;
  image.pixels.resize(static_cast<size_t>(rgb.cols) * rgb.rows * 3);
  for (int y = 0; y < rgb.rows; ++y) {
    std::copy(rgb.ptr<uint8_t>(y), rgb.ptr<uint8_t>(y) + 3 * rgb.cols,
              image.pixels.begin() + static_cast<long>(y) * 3 * rgb.cols);
  }
  return image;
}

}  // namespace scal3r
