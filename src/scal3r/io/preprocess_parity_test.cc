// The reference's image preprocessing against Pillow 9.4's results in $SCAL3R_PREPROCESS_FIXTURE
// (default ../shared/fixtures/preprocess): sizes, filter choice, crop boxes, and the pixels
// (exact for PNG inputs, within one gray level for JPEG decoding), plus the normalised checksum.
#include <cmath>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/io/image_preprocess.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

std::filesystem::path FixtureDir() { return testing::DataDir("SCAL3R_PREPROCESS_FIXTURE", "fixtures/preprocess"); }

TEST(PreprocessParity, MatchesPillow) {
  const auto dir = FixtureDir();
  SCAL3R_SKIP_IF_MISSING(dir / "expected.json");
  std::ifstream in(dir / "expected.json");
  const nlohmann::json expected = nlohmann::json::parse(in);
  ASSERT_FALSE(expected.at("cases").empty());
  for (const auto& c : expected.at("cases")) {
    const std::string file = c.at("file").get<std::string>();
    SCOPED_TRACE(file);
    const RgbImage image = ReadImageRgb(dir / file);
    const auto after = c.at("after_exif_wh").get<std::vector<int>>();
    EXPECT_EQ(image.width, after[0]);
    EXPECT_EQ(image.height, after[1]);
    const bool exact = file.size() >= 4 && file.compare(file.size() - 4, 4, ".png") == 0;
    for (const int size : {512, 224}) {
      const std::string key = "size_" + std::to_string(size);
      if (!c.contains(key)) continue;
      SCOPED_TRACE(key);
      const auto& e = c.at(key);
      const PreprocessedImage out = PreprocessLikeCut3r(image, size);
      EXPECT_EQ(out.resized_width, e.at("resized_wh")[0].get<int>());
      EXPECT_EQ(out.resized_height, e.at("resized_wh")[1].get<int>());
      EXPECT_EQ(out.filter == PilFilter::kLanczos ? "lanczos" : "bicubic", e.at("interp").get<std::string>());
      const auto box = e.at("crop_box_ltrb").get<std::vector<int>>();
      EXPECT_EQ((std::vector<int>{out.crop_left, out.crop_top, out.crop_right, out.crop_bottom}), box);
      const RgbImage reference = ReadImageRgb(dir / e.at("expected_png").get<std::string>());
      ASSERT_EQ(out.image.width, reference.width);
      ASSERT_EQ(out.image.height, reference.height);
      int max_diff = 0;
      size_t differing = 0;
      for (size_t i = 0; i < reference.pixels.size(); ++i) {
        const int d = std::abs(static_cast<int>(out.image.pixels[i]) - static_cast<int>(reference.pixels[i]));
        max_diff = std::max(max_diff, d);
        differing += d > 0 ? 1 : 0;
      }
      if (exact) {
        EXPECT_EQ(max_diff, 0) << differing << " values differ";
      } else {
        EXPECT_LE(max_diff, 1) << differing << " values differ";
      }
      double sum = 0.0;
      for (const float v : NormalizeToPlanes(out.image)) sum += v;
      const double expected_sum = e.at("normalized_sum").get<double>();
      if (exact) {
        EXPECT_NEAR(sum, expected_sum, 1e-6 * std::abs(expected_sum) + 1e-3);
      }
    }
  }
}

TEST(Preprocess, PillowResizeBasics) {
  // A constant image stays constant under both filters (coefficients sum to one).
  RgbImage flat;
  flat.width = 37;
  flat.height = 23;
  flat.pixels.assign(37 * 23 * 3, 200);
  for (PilFilter f : {PilFilter::kLanczos, PilFilter::kBicubic}) {
    const RgbImage r = ResizeLikePillow(flat, 16, 41, f);
    EXPECT_EQ(r.width, 16);
    EXPECT_EQ(r.height, 41);
    for (uint8_t v : r.pixels) EXPECT_EQ(v, 200);
  }
  EXPECT_THROW(PreprocessLikeCut3r(flat, 300), Error);
  EXPECT_THROW(ReadImageRgb("/nonexistent/frame.png"), Error);
  EXPECT_THROW(Crop(flat, 0, 0, 40, 10), Error);
}

}  // namespace
}  // namespace scal3r
