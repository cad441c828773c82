#include "scal3r/io/model_metadata.h"

#include <cmath>
#include <cstdlib>

#include "scal3r/io/checkpoint.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {

ModelMetadata ReadModelMetadata(const std::filesystem::path& path) {
  ModelMetadata m;
  for (const auto& [key, value] : LoadCheckpoint(path).metadata) {
    if (key == "scal3r_input") {
      SCAL3R_THROW_CHECK(ParseWxH(value, &m.input_width, &m.input_height) && m.input_width > 0 && m.input_height > 0)
          << path.string() << ": metadata scal3r_input '" << value << "' is not WxH";
    } else if (key == "scal3r_loop_input") {
      char* end = nullptr;
      const long v = std::strtol(value.c_str(), &end, 10);
      SCAL3R_THROW_CHECK(!value.empty() && *end == '\0' && v > 0 && v < 100000)
          << path.string() << ": metadata scal3r_loop_input '" << value << "' is not a positive size";
      m.loop_input = static_cast<int>(v);
    } else if (key == "scal3r_loop_threshold") {
      char* end = nullptr;
      const double v = std::strtod(value.c_str(), &end);
      SCAL3R_THROW_CHECK(!value.empty() && *end == '\0' && v >= -1.0 && v <= 1.0)
          << path.string() << ": metadata scal3r_loop_threshold '" << value << "' is not a similarity in [-1, 1]";
      m.loop_threshold = v;
    } else if (key == "scal3r_min_confidence") {
      char* end = nullptr;
      const double v = std::strtod(value.c_str(), &end);
      SCAL3R_THROW_CHECK(!value.empty() && *end == '\0' && v >= 0.0 && std::isfinite(v))
          << path.string() << ": metadata scal3r_min_confidence '" << value << "' is not a confidence >= 0";
      m.min_confidence = v;
    }
  }
  return m;
}

}  // namespace scal3r
