// Images and the reference's preprocessing (CUT3R load_images, spec cut3r.md section 4;
// fixture ../shared/fixtures/preprocess): decode with the EXIF orientation applied, resize with
// Pillow's antialiased resampling reproduced exactly (8-bit fixed point, as Pillow 9.4's
// ImagingResample), centre crop to multiples of 16, normalise to [-1, 1].
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

namespace scal3r {

struct RgbImage {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> pixels;  // [H, W, 3] row-major, RGB
  uint8_t at(int x, int y, int c) const { return pixels[(static_cast<size_t>(y) * width + x) * 3 + c]; }
};

// Decodes PNG / JPEG / BMP with the EXIF orientation applied, as RGB. Throws scal3r::Error naming
// the file when it cannot be read or decoded.
RgbImage ReadImageRgb(const std::filesystem::path& path);

// Writes PNG (or any format OpenCV knows by the extension). Throws scal3r::Error naming the path.
void WriteImageRgb(const std::filesystem::path& path, const RgbImage& image);

enum class PilFilter { kBicubic, kLanczos };

// Pixels [left, right) x [top, bottom). Throws scal3r::Error for a box outside the image.
RgbImage Crop(const RgbImage& image, int left, int top, int right, int bottom);

// Pillow's Image.resize(size, BICUBIC | LANCZOS): separable, horizontal pass first, filter support
// scaled by the downscale factor, coefficients in 22-bit fixed point, rounding and clipping as
// Pillow does, so results match Pillow byte for byte.
RgbImage ResizeLikePillow(const RgbImage& image, int width, int height, PilFilter filter);

// The pixels inside [left, right) x [top, bottom) (must lie inside the image).
RgbImage Crop(const RgbImage& image, int left, int top, int right, int bottom);

struct PreprocessedImage {
  RgbImage image;          // the cropped result
  int resized_width = 0;   // after the resize, before the crop
  int resized_height = 0;
  PilFilter filter = PilFilter::kLanczos;
  int crop_left = 0, crop_top = 0, crop_right = 0, crop_bottom = 0;
};

// The reference's rule for size 512 (long side -> 512; crop to multiples of 16, square images to
// 4:3) or 224 (short side ~224 by the long-side rule round(224 * max(W/H, H/W)); square centre
// crop). Throws scal3r::Error for other sizes or images too small to crop.
PreprocessedImage PreprocessLikeCut3r(const RgbImage& image, int size);

// STream3R's eval loader (load_images_for_eval, stream3r.md 1.2) for a size that is a multiple of
// 14 (518 in the reference): long side -> size (Lanczos when shrinking, bicubic when enlarging),
// then to (2 hw, 2 hh) with hw = ((2 cx) // 14) * 7, hh likewise (3/4 of hw for square images):
// a centre crop (crop = true) or a Lanczos resize (crop = false, the reference's default).
PreprocessedImage PreprocessLikeStream3r(const RgbImage& image, int size, bool crop);

// A fixed network size (what a model trained at width x height reads, e.g. the embedded model):
// resize so that the image covers width x height (Lanczos when shrinking, bicubic when
// enlarging; the aspect ratio kept), then crop the centre. Throws scal3r::Error for a
// non-positive size.
PreprocessedImage PreprocessToSize(const RgbImage& image, int width, int height);

// (x / 255 - 0.5) / 0.5 as a [3, H, W] float array (RGB planes).
std::vector<float> NormalizeToPlanes(const RgbImage& image);

}  // namespace scal3r
