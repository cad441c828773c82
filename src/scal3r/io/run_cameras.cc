#include "scal3r/io/run_cameras.h"

#include <algorithm>

#include <nlohmann/json.hpp>

#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

nlohmann::ordered_json ToJson(const PinholeIntrinsics& k) {
  return {{"fx", k.fx}, {"fy", k.fy}, {"cx", k.cx}, {"cy", k.cy}};
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

PinholeIntrinsics RunCameras::FrameIntrinsics(size_t i) const {
  return calibration ? calibration->intrinsics : frames.at(i).original;
}

PinholeIntrinsics RunCameras::SharedIntrinsics() const {
  return calibration ? calibration->intrinsics : median_original;
}

void ComputeMedianIntrinsics(RunCameras* c) {
  auto median_of = [&](PinholeIntrinsics RunFrameCamera::*which) {
    std::vector<double> fx, fy, cx, cy;
    for (const RunFrameCamera& f : c->frames) {
      const PinholeIntrinsics& k = f.*which;
      fx.push_back(k.fx);
      fy.push_back(k.fy);
      cx.push_back(k.cx);
      cy.push_back(k.cy);
    }
    return PinholeIntrinsics{Median(fx), Median(fy), Median(cx), Median(cy)};
  };
  c->median_network = median_of(&RunFrameCamera::network);
  c->median_original = median_of(&RunFrameCamera::original);
}

void WriteRunCameras(const std::filesystem::path& path, const RunCameras& c) {
  nlohmann::ordered_json j;
  j["convention"] = "pinhole, pixels, OpenCV: the centre of the top-left pixel is (0, 0)";
  j["source"] = c.source;
  j["network"] = {{"width", c.network_width}, {"height", c.network_height}};
  j["sequence"] = {{"network", ToJson(c.median_network)}, {"original", ToJson(c.median_original)}};
  if (c.calibration) {
    j["calibration"] = {{"width", c.calibration->width}, {"height", c.calibration->height},
                        {"intrinsics", ToJson(c.calibration->intrinsics)},
                        {"distortion", c.calibration->distortion}};
  } else {
    j["calibration"] = nullptr;
  }
  nlohmann::ordered_json frames = nlohmann::ordered_json::array();
  for (const RunFrameCamera& f : c.frames) {
    frames.push_back({{"index", f.index}, {"name", f.name}, {"timestamp", f.timestamp}, {"keyframe", f.keyframe},
                      {"width", f.width}, {"height", f.height}, {"network", ToJson(f.network)},
                      {"original", ToJson(f.original)}});
  }
  j["frames"] = std::move(frames);
  WriteFileAtomically(path, j.dump(1) + "\n");
}

RunCameras ReadRunCameras(const std::filesystem::path& path) {
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(path))
      << path.string() << ": not found (runs before intrinsics were recorded lack it: rerun scal3r run)";
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ReadFileToString(path));
  } catch (const nlohmann::json::exception& e) {
    SCAL3R_THROW_CHECK(false) << path.string() << ": not valid JSON (" << e.what() << ")";
  }
  RunCameras c;
  std::string key;
  auto k_of = [&](const nlohmann::json& o) {
    return PinholeIntrinsics{o.at("fx").get<double>(), o.at("fy").get<double>(), o.at("cx").get<double>(),
                             o.at("cy").get<double>()};
  };
  try {
    key = "source";
    c.source = j.at("source").get<std::string>();
    key = "network";
    c.network_width = j.at("network").at("width").get<int>();
    c.network_height = j.at("network").at("height").get<int>();
    key = "sequence";
    c.median_network = k_of(j.at("sequence").at("network"));
    c.median_original = k_of(j.at("sequence").at("original"));
    key = "calibration";
    if (j.contains("calibration") && !j["calibration"].is_null()) {
      CameraCalibration cal;
      const auto& o = j["calibration"];
      cal.width = o.at("width").get<int>();
      cal.height = o.at("height").get<int>();
      cal.intrinsics = k_of(o.at("intrinsics"));
      cal.distortion = o.at("distortion").get<std::vector<double>>();
      c.calibration = cal;
    }
    const auto& frames = j.at("frames");
    for (size_t i = 0; i < frames.size(); ++i) {
      key = "frames[" + std::to_string(i) + "]";
      const auto& o = frames[i];
      RunFrameCamera f;
      f.index = o.at("index").get<int64_t>();
      f.name = o.at("name").get<std::string>();
      f.timestamp = o.at("timestamp").get<double>();
      f.keyframe = o.at("keyframe").get<bool>();
      f.width = o.at("width").get<int>();
      f.height = o.at("height").get<int>();
      f.network = k_of(o.at("network"));
      f.original = k_of(o.at("original"));
      c.frames.push_back(f);
    }
  } catch (const nlohmann::json::exception& e) {
    SCAL3R_THROW_CHECK(false) << path.string() << ": '" << key << "': " << e.what();
  }
  return c;
}

}  // namespace scal3r
