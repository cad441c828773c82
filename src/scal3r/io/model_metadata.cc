#include "scal3r/io/model_metadata.h"

#include <cmath>
#include <cstdlib>

#include "scal3r/io/checkpoint.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace {

// The whole of `text` as a number (strtod: no trailing characters), else false.
bool ParseNumber(const std::string& text, double* value) {
  char* end = nullptr;
  *value = std::strtod(text.c_str(), &end);
  return !text.empty() && *end == '\0' && std::isfinite(*value);
}

// The whole of `text` as a base-10 integer, else false.
bool ParseInteger(const std::string& text, long* value) {
  char* end = nullptr;
  *value = std::strtol(text.c_str(), &end, 10);
  return !text.empty() && *end == '\0';
}

}  // namespace

ModelMetadata ParseModelMetadata(const std::vector<std::pair<std::string, std::string>>& metadata,
                                 const std::string& source) {
  ModelMetadata m;
  for (const auto& [key, value] : metadata) {
    double v = 0.0;
    long n = 0;
    if (key == "scal3r_input") {
      SCAL3R_THROW_CHECK(ParseWxH(value, &m.input_width, &m.input_height) && m.input_width > 0 && m.input_height > 0)
          << source << ": metadata scal3r_input '" << value << "' is not WxH";
    } else if (key == "scal3r_loop_input") {
      SCAL3R_THROW_CHECK(ParseInteger(value, &n) && n > 0 && n < 100000)
          << source << ": metadata scal3r_loop_input '" << value << "' is not a positive size";
      m.loop_input = static_cast<int>(n);
    } else if (key == "scal3r_loop_model") {
      m.loop_model = value;
    } else if (key == "scal3r_loop_threshold") {
      SCAL3R_THROW_CHECK(ParseNumber(value, &v) && v >= -1.0 && v <= 1.0)
          << source << ": metadata scal3r_loop_threshold '" << value << "' is not a similarity in [-1, 1]";
      m.loop_threshold = v;
    } else if (key == "scal3r_min_confidence") {
      SCAL3R_THROW_CHECK(ParseNumber(value, &v) && v >= 0.0)
          << source << ": metadata scal3r_min_confidence '" << value << "' is not a confidence >= 0";
      m.min_confidence = v;
    }
  }
  return m;
}

ModelMetadata ReadModelMetadata(const std::filesystem::path& path) {
  return ParseModelMetadata(LoadCheckpoint(path).metadata, path.string());
}

}  // namespace scal3r
