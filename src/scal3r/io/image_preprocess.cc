#include "scal3r/io/image_preprocess.h"

#include <algorithm>
#include <cfenv>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "scal3r/io/opencv_image.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

constexpr int kPrecisionBits = 32 - 8 - 2;  // Pillow's PRECISION_BITS

double BicubicFilter(double x) {
  constexpr double a = -0.5;
  if (x < 0.0) x = -x;
  if (x < 1.0) return ((a + 2.0) * x - (a + 3.0)) * x * x + 1;
  if (x < 2.0) return (((x - 5) * x + 8) * x - 4) * a;
  return 0.0;
}

double Sinc(double x) {
  if (x == 0.0) return 1.0;
  x = x * M_PI;
  return std::sin(x) / x;
}

double LanczosFilter(double x) {
  if (-3.0 <= x && x < 3.0) return Sinc(x) * Sinc(x / 3);
  return 0.0;
}

struct Coefficients {
  int ksize = 0;
  std::vector<int> bounds;  // per output: xmin, count
  std::vector<int> kk;      // fixed point, ksize per output
};

// Pillow's precompute_coeffs + normalize_coeffs_8bpc for the box [0, in_size).
Coefficients Precompute(int in_size, int out_size, PilFilter filter) {
  const double support_base = filter == PilFilter::kLanczos ? 3.0 : 2.0;
  const double scale = static_cast<double>(in_size) / out_size;
  const double filterscale = std::max(scale, 1.0);
  const double support = support_base * filterscale;
  Coefficients c;
  c.ksize = static_cast<int>(std::ceil(support)) * 2 + 1;
  c.bounds.resize(2 * static_cast<size_t>(out_size));
  std::vector<double> pre(static_cast<size_t>(out_size) * c.ksize, 0.0);
  for (int xx = 0; xx < out_size; ++xx) {
    const double center = (xx + 0.5) * scale;
    const double ss = 1.0 / filterscale;
    int xmin = static_cast<int>(center - support + 0.5);
    if (xmin < 0) xmin = 0;
    int xmax = static_cast<int>(center + support + 0.5);
    if (xmax > in_size) xmax = in_size;
    xmax -= xmin;
    double* k = &pre[static_cast<size_t>(xx) * c.ksize];
    double ww = 0.0;
    for (int x = 0; x < xmax; ++x) {
      const double w = filter == PilFilter::kLanczos ? LanczosFilter((x + xmin - center + 0.5) * ss)
                                                     : BicubicFilter((x + xmin - center + 0.5) * ss);
      k[x] = w;
      ww += w;
    }
    for (int x = 0; x < xmax; ++x) {
      if (ww != 0.0) k[x] /= ww;
    }
    c.bounds[2 * static_cast<size_t>(xx)] = xmin;
    c.bounds[2 * static_cast<size_t>(xx) + 1] = xmax;
  }
  c.kk.resize(pre.size());
  for (size_t i = 0; i < pre.size(); ++i) {
    c.kk[i] = pre[i] < 0 ? static_cast<int>(-0.5 + pre[i] * (1 << kPrecisionBits))
                         : static_cast<int>(0.5 + pre[i] * (1 << kPrecisionBits));
  }
  return c;
}

uint8_t Clip8(int64_t in) {
  if (in >= (int64_t{1} << kPrecisionBits << 8)) return 255;
  if (in <= 0) return 0;
  return static_cast<uint8_t>(in >> kPrecisionBits);
}

// Pillow's ImagingResampleHorizontal_8bpc on rows [y0, y0 + rows) of `in`.
RgbImage ResampleHorizontal(const RgbImage& in, int out_width, int y0, int rows, const Coefficients& c) {
  RgbImage out;
  out.width = out_width;
  out.height = rows;
  out.pixels.resize(static_cast<size_t>(out_width) * rows * 3);
  for (int y = 0; y < rows; ++y) {
    for (int xx = 0; xx < out_width; ++xx) {
      const int xmin = c.bounds[2 * static_cast<size_t>(xx)], xmax = c.bounds[2 * static_cast<size_t>(xx) + 1];
      const int* k = &c.kk[static_cast<size_t>(xx) * c.ksize];
      for (int ch = 0; ch < 3; ++ch) {
        int64_t ss = int64_t{1} << (kPrecisionBits - 1);
        for (int x = 0; x < xmax; ++x) ss += static_cast<int64_t>(in.at(x + xmin, y + y0, ch)) * k[x];
        out.pixels[(static_cast<size_t>(y) * out_width + xx) * 3 + ch] = Clip8(ss);
      }
    }
  }
  return out;
}

RgbImage ResampleVertical(const RgbImage& in, int out_height, const Coefficients& c, int shift) {
  RgbImage out;
  out.width = in.width;
  out.height = out_height;
  out.pixels.resize(static_cast<size_t>(in.width) * out_height * 3);
  for (int yy = 0; yy < out_height; ++yy) {
    const int ymin = c.bounds[2 * static_cast<size_t>(yy)] - shift, ymax = c.bounds[2 * static_cast<size_t>(yy) + 1];
    const int* k = &c.kk[static_cast<size_t>(yy) * c.ksize];
    for (int x = 0; x < in.width; ++x) {
      for (int ch = 0; ch < 3; ++ch) {
        int64_t ss = int64_t{1} << (kPrecisionBits - 1);
        for (int y = 0; y < ymax; ++y) ss += static_cast<int64_t>(in.at(x, y + ymin, ch)) * k[y];
        out.pixels[(static_cast<size_t>(yy) * in.width + x) * 3 + ch] = Clip8(ss);
      }
    }
  }
  return out;
}

// Python's round(): ties to even.
int RoundHalfEven(double x) { return static_cast<int>(std::nearbyint(x)); }

}  // namespace

RgbImage ReadImageRgb(const std::filesystem::path& path) {
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(path)) << "cannot read image " << path.string()
                                                             << ": no such file";
  // IMREAD_COLOR applies the EXIF orientation (as Pillow's exif_transpose).
  const cv::Mat bgr = cv::imread(path.string(), cv::IMREAD_COLOR);
  SCAL3R_THROW_CHECK(!bgr.empty()) << "cannot decode image " << path.string();
  return RgbImageFromBgr(bgr);
}

void WriteImageRgb(const std::filesystem::path& path, const RgbImage& image) {
  cv::Mat rgb(image.height, image.width, CV_8UC3, const_cast<uint8_t*>(image.pixels.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  bool ok = false;
  try {
    ok = cv::imwrite(path.string(), bgr);
  } catch (const cv::Exception& e) {
    SCAL3R_THROW() << "cannot write image " << path.string() << ": " << e.what();
  }
  SCAL3R_THROW_CHECK(ok) << "cannot write image " << path.string();
}

RgbImage ResizeLikePillow(const RgbImage& image, int width, int height, PilFilter filter) {
  SCAL3R_THROW_CHECK(width > 0 && height > 0 && image.width > 0 && image.height > 0)
      << "cannot resize a " << image.width << "x" << image.height << " image to " << width << "x" << height;
  const bool need_horizontal = width != image.width;
  const bool need_vertical = height != image.height;
  const Coefficients horizontal = Precompute(image.width, width, filter);
  const Coefficients vertical = Precompute(image.height, height, filter);
  const int ybox_first = vertical.bounds[0];
  const int ybox_last = vertical.bounds[2 * static_cast<size_t>(height) - 2] + vertical.bounds[2 * static_cast<size_t>(height) - 1];
  RgbImage current = image;
  int shift = 0;
  if (need_horizontal) {
    current = ResampleHorizontal(image, width, ybox_first, ybox_last - ybox_first, horizontal);
    shift = ybox_first;
  }
  if (need_vertical) current = ResampleVertical(current, height, vertical, shift);
  return current;
}

RgbImage Crop(const RgbImage& image, int left, int top, int right, int bottom) {
  SCAL3R_THROW_CHECK(left >= 0 && top >= 0 && right <= image.width && bottom <= image.height &&
                     left < right && top < bottom)
      << "crop box (" << left << ", " << top << ", " << right << ", " << bottom << ") outside a "
      << image.width << "x" << image.height << " image";
  RgbImage out;
  out.width = right - left;
  out.height = bottom - top;
  out.pixels.resize(static_cast<size_t>(out.width) * out.height * 3);
  for (int y = 0; y < out.height; ++y) {
    std::copy_n(image.pixels.begin() + ((static_cast<long>(y) + top) * image.width + left) * 3, out.width * 3,
                out.pixels.begin() + static_cast<long>(y) * out.width * 3);
  }
  return out;
}

PreprocessedImage PreprocessLikeCut3r(const RgbImage& image, int size) {
  SCAL3R_THROW_CHECK(size == 512 || size == 224) << "preprocessing size must be 512 or 224 (got " << size << ")";
  const int W1 = image.width, H1 = image.height;
  const double long_edge =
      size == 512 ? 512.0
                  : static_cast<double>(RoundHalfEven(224.0 * std::max(static_cast<double>(W1) / H1,
                                                                       static_cast<double>(H1) / W1)));
  const int S = std::max(W1, H1);
  PreprocessedImage out;
  out.filter = S > long_edge ? PilFilter::kLanczos : PilFilter::kBicubic;
  out.resized_width = RoundHalfEven(W1 * long_edge / S);
  out.resized_height = RoundHalfEven(H1 * long_edge / S);
  const RgbImage resized = ResizeLikePillow(image, out.resized_width, out.resized_height, out.filter);
  const int W = resized.width, H = resized.height;
  const int cx = W / 2, cy = H / 2;
  double halfw, halfh;
  if (size == 512) {
    halfw = ((2 * cx) / 16) * 8;
    halfh = ((2 * cy) / 16) * 8;
    if (W == H) halfh = 3.0 * halfw / 4.0;
  } else {
    halfw = halfh = std::min(cx, cy);
  }
  out.crop_left = RoundHalfEven(cx - halfw);
  out.crop_top = RoundHalfEven(cy - halfh);
  out.crop_right = RoundHalfEven(cx + halfw);
  out.crop_bottom = RoundHalfEven(cy + halfh);
  SCAL3R_THROW_CHECK(out.crop_right > out.crop_left && out.crop_bottom > out.crop_top)
      << "image of " << W1 << "x" << H1 << " is too small to preprocess";
  out.image = Crop(resized, out.crop_left, out.crop_top, out.crop_right, out.crop_bottom);
  return out;
}

PreprocessedImage PreprocessLikeStream3r(const RgbImage& image, int size, bool crop) {
  SCAL3R_THROW_CHECK(size >= 28 && size % 14 == 0) << "STream3R preprocessing size must be a multiple of 14 (got " << size << ")";
  const int W1 = image.width, H1 = image.height;
  const int S = std::max(W1, H1);
  PreprocessedImage out;
  out.filter = S > size ? PilFilter::kLanczos : PilFilter::kBicubic;
  out.resized_width = RoundHalfEven(static_cast<double>(W1) * size / S);
  out.resized_height = RoundHalfEven(static_cast<double>(H1) * size / S);
  const RgbImage resized = ResizeLikePillow(image, out.resized_width, out.resized_height, out.filter);
  const int W = resized.width, H = resized.height;
  const int cx = W / 2, cy = H / 2;
  const int halfw = ((2 * cx) / 14) * 7;
  int halfh = ((2 * cy) / 14) * 7;
  if (W == H) halfh = 3 * halfw / 4;
  SCAL3R_THROW_CHECK(halfw > 0 && halfh > 0) << "image of " << W1 << "x" << H1 << " is too small to preprocess";
  if (crop) {
    out.crop_left = cx - halfw;
    out.crop_top = cy - halfh;
    out.crop_right = cx + halfw;
    out.crop_bottom = cy + halfh;
    out.image = Crop(resized, out.crop_left, out.crop_top, out.crop_right, out.crop_bottom);
  } else {
    out.crop_right = W;
    out.crop_bottom = H;
    out.image = ResizeLikePillow(resized, 2 * halfw, 2 * halfh, PilFilter::kLanczos);
  }
  return out;
}

PreprocessedImage PreprocessToSize(const RgbImage& image, int width, int height) {
  SCAL3R_THROW_CHECK(width > 0 && height > 0) << "network input size " << width << "x" << height << " is not positive";
  SCAL3R_THROW_CHECK(image.width > 0 && image.height > 0) << "empty image";
  const double scale = std::max(static_cast<double>(width) / image.width, static_cast<double>(height) / image.height);
  PreprocessedImage out;
  out.filter = scale < 1.0 ? PilFilter::kLanczos : PilFilter::kBicubic;
  out.resized_width = std::max(width, static_cast<int>(std::lround(image.width * scale)));
  out.resized_height = std::max(height, static_cast<int>(std::lround(image.height * scale)));
  const RgbImage resized = ResizeLikePillow(image, out.resized_width, out.resized_height, out.filter);
  out.crop_left = (out.resized_width - width) / 2;
  out.crop_top = (out.resized_height - height) / 2;
  out.crop_right = out.crop_left + width;
  out.crop_bottom = out.crop_top + height;
  out.image = Crop(resized, out.crop_left, out.crop_top, out.crop_right, out.crop_bottom);
  return out;
}

std::vector<float> NormalizeToPlanes(const RgbImage& image) {
  const size_t n = static_cast<size_t>(image.width) * image.height;
  std::vector<float> planes(3 * n);
  for (size_t i = 0; i < n; ++i) {
    for (int c = 0; c < 3; ++c) {
      planes[static_cast<size_t>(c) * n + i] = (image.pixels[i * 3 + c] / 255.0f - 0.5f) / 0.5f;
    }
  }
  return planes;
}

}  // namespace scal3r
