#include "scal3r/render/synth.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/io/benchmark_datasets.h"
#include "scal3r/io/npy.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/render/random.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace render {
namespace {

std::string StampName(double t) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.6f", t);
  return buffer;
}

std::string Index6(int64_t i) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%06lld", static_cast<long long>(i));
  return buffer;
}

// Smooth drift in [-1, 1] (three slow sinusoids), seeded per channel.
double Drift(uint64_t seed, int channel, double t) {
  SplitMix64 rng(HashCombine(seed, 0xD21F7 + static_cast<uint64_t>(channel)));
  double v = 0;
  for (int k = 0; k < 3; ++k) {
    const double f = rng.Uniform(0.02, 0.12), phi = rng.Uniform(0.0, 2.0 * M_PI);
    v += std::sin(2.0 * M_PI * f * t + phi) / 3.0;
  }
  return v;
}

template <typename T>
T JsonGet(const nlohmann::json& j, const char* key, const T& fallback, const std::string& what) {
  if (!j.contains(key)) return fallback;
  try {
    return j.at(key).get<T>();
  } catch (const nlohmann::json::exception& e) {
    SCAL3R_THROW() << what << ": key '" << key << "' has the wrong type (" << e.what() << ")";
  }
}

}  // namespace

bool SynthOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(width, 8);
  SCAL3R_CHECK_OPTION_GE(height, 8);
  SCAL3R_CHECK_OPTION_GT(hfov_deg, 1.0);
  SCAL3R_CHECK_OPTION_LT(hfov_deg, 170.0);
  SCAL3R_CHECK_OPTION_GE(noise_sigma, 0.0);
  SCAL3R_CHECK_OPTION_GE(motion_blur_samples, 0);
  if (layout != "tartanair" && layout != "tum" && layout != "kitti" && layout != "7scenes") {
    spdlog::error("invalid option: layout '{}' (tartanair, tum, kitti, 7scenes)", layout);
    return false;
  }
  return world.Check() && path.Check();
}

nlohmann::ordered_json SynthOptionsToJson(const SynthOptions& o) {
  nlohmann::ordered_json j;
  j["world"] = o.world.kind;
  j["seed"] = o.world.seed;
  j["route"] = o.path.route;
  j["frames"] = o.path.frames;
  j["fps"] = o.path.fps;
  j["speed_mps"] = o.path.speed_mps;
  j["wobble"] = o.path.wobble;
  j["width"] = o.width;
  j["height"] = o.height;
  j["hfov_deg"] = o.hfov_deg;
  j["shadows"] = o.shadows;
  j["photometric_jitter"] = o.photometric_jitter;
  j["vignetting"] = o.vignetting;
  j["noise_sigma"] = o.noise_sigma;
  j["motion_blur_samples"] = o.motion_blur_samples;
  j["photo_textures"] = o.world.photo_textures;
  j["photo_dir"] = o.world.photo_dir.string();
  j["texture_size"] = o.world.texture_size;
  j["furniture_meshes"] = o.world.furniture_meshes;
  j["furniture_catalog"] = o.world.furniture_catalog.string();
  j["indoor_cells"] = {o.world.indoor_cells_x, o.world.indoor_cells_y};
  j["outdoor_blocks"] = o.world.outdoor_blocks;
  j["layout"] = o.layout;
  return j;
}

SynthOptions SynthOptionsFromJson(const nlohmann::json& j, const std::string& what) {
  SCAL3R_THROW_CHECK(j.is_object()) << what << ": not a JSON object";
  static const char* known[] = {"world", "seed", "route", "frames", "fps", "speed_mps", "wobble", "width", "height",
                                "hfov_deg", "shadows", "photometric_jitter", "vignetting", "noise_sigma",
                                "motion_blur_samples", "photo_textures", "photo_dir", "texture_size", "indoor_cells",
                                "outdoor_blocks", "layout", "furniture_meshes", "furniture_catalog", "furniture_models", "scal3r_version", "intrinsics", "route_length_m",
                                "revisit_pairs", "gl", "photo_files", "triangles"};
  for (const auto& item : j.items()) {
    bool ok = false;
    for (const char* k : known) ok = ok || item.key() == k;
    SCAL3R_THROW_CHECK(ok) << what << ": unknown key '" << item.key() << "'";
  }
  SynthOptions o;
  o.world.kind = JsonGet<std::string>(j, "world", o.world.kind, what);
  o.world.seed = JsonGet<uint64_t>(j, "seed", o.world.seed, what);
  o.path.seed = o.world.seed;
  o.path.route = JsonGet<std::string>(j, "route", o.path.route, what);
  o.path.frames = JsonGet<int64_t>(j, "frames", o.path.frames, what);
  o.path.fps = JsonGet<double>(j, "fps", o.path.fps, what);
  o.path.speed_mps = JsonGet<double>(j, "speed_mps", o.path.speed_mps, what);
  o.path.wobble = JsonGet<double>(j, "wobble", o.path.wobble, what);
  o.width = JsonGet<int>(j, "width", o.width, what);
  o.height = JsonGet<int>(j, "height", o.height, what);
  o.hfov_deg = JsonGet<double>(j, "hfov_deg", o.hfov_deg, what);
  o.shadows = JsonGet<bool>(j, "shadows", o.shadows, what);
  o.photometric_jitter = JsonGet<bool>(j, "photometric_jitter", o.photometric_jitter, what);
  o.vignetting = JsonGet<bool>(j, "vignetting", o.vignetting, what);
  o.noise_sigma = JsonGet<double>(j, "noise_sigma", o.noise_sigma, what);
  o.motion_blur_samples = JsonGet<int>(j, "motion_blur_samples", o.motion_blur_samples, what);
  o.world.photo_textures = JsonGet<bool>(j, "photo_textures", o.world.photo_textures, what);
  o.world.photo_dir = JsonGet<std::string>(j, "photo_dir", o.world.photo_dir.string(), what);
  o.world.texture_size = JsonGet<int>(j, "texture_size", o.world.texture_size, what);
  o.world.furniture_meshes = JsonGet<bool>(j, "furniture_meshes", o.world.furniture_meshes, what);
  o.world.furniture_catalog = JsonGet<std::string>(j, "furniture_catalog", o.world.furniture_catalog.string(), what);
  if (j.contains("indoor_cells")) {
    const auto cells = JsonGet<std::vector<int>>(j, "indoor_cells", {}, what);
    SCAL3R_THROW_CHECK(cells.size() == 2) << what << ": 'indoor_cells' must be [x, y]";
    o.world.indoor_cells_x = cells[0];
    o.world.indoor_cells_y = cells[1];
  }
  o.world.outdoor_blocks = JsonGet<int>(j, "outdoor_blocks", o.world.outdoor_blocks, what);
  o.layout = JsonGet<std::string>(j, "layout", o.layout, what);
  SCAL3R_THROW_CHECK(o.Check()) << what << ": invalid synthetic-sequence options";
  return o;
}

bool IsSynthSpec(const std::string& input) { return input.rfind("synth:", 0) == 0; }

SynthOptions ParseSynthSpec(const std::string& spec) {
  SCAL3R_THROW_CHECK(IsSynthSpec(spec)) << "'" << spec << "' is not a synth: input";
  const std::string body = spec.substr(6);
  const size_t q = body.find('?');
  SynthOptions o;
  o.world.kind = body.substr(0, q);
  SCAL3R_THROW_CHECK(o.world.kind == "indoor" || o.world.kind == "outdoor")
      << spec << ": unknown world '" << o.world.kind << "' (synth:indoor or synth:outdoor)";
  if (q != std::string::npos) {
    std::stringstream ss(body.substr(q + 1));
    std::string item;
    while (std::getline(ss, item, '&')) {
      if (item.empty()) continue;
      const size_t eq = item.find('=');
      SCAL3R_THROW_CHECK(eq != std::string::npos) << spec << ": '" << item << "' is not key=value";
      const std::string key = item.substr(0, eq), value = item.substr(eq + 1);
      auto number = [&]() {
        char* end = nullptr;
        const double v = std::strtod(value.c_str(), &end);
        SCAL3R_THROW_CHECK(!value.empty() && end != nullptr && *end == '\0' && std::isfinite(v))
            << spec << ": '" << key << "' must be a number (got '" << value << "')";
        return v;
      };
      auto flag = [&]() {
        SCAL3R_THROW_CHECK(value == "0" || value == "1") << spec << ": '" << key << "' must be 0 or 1 (got '" << value << "')";
        return value == "1";
      };
      if (key == "seed") {
        o.world.seed = static_cast<uint64_t>(number());
      } else if (key == "frames") {
        o.path.frames = static_cast<int64_t>(number());
      } else if (key == "size") {
        SCAL3R_THROW_CHECK(ParseWxH(value, &o.width, &o.height)) << spec << ": 'size' must be WxH (got '" << value << "')";
      } else if (key == "route") {
        o.path.route = value;
      } else if (key == "fps") {
        o.path.fps = number();
      } else if (key == "speed") {
        o.path.speed_mps = number();
      } else if (key == "hfov") {
        o.hfov_deg = number();
      } else if (key == "noise") {
        o.noise_sigma = number();
      } else if (key == "blur") {
        o.motion_blur_samples = static_cast<int>(number());
      } else if (key == "wobble") {
        o.path.wobble = number();
      } else if (key == "shadows") {
        o.shadows = flag();
      } else if (key == "jitter") {
        o.photometric_jitter = flag();
      } else if (key == "vignette") {
        o.vignetting = flag();
      } else if (key == "photos") {
        o.world.photo_textures = flag();
      } else if (key == "meshes") {
        o.world.furniture_meshes = flag();
      } else {
        SCAL3R_THROW() << spec << ": unknown key '" << key
                       << "' (seed, frames, size, route, fps, speed, hfov, noise, blur, wobble, shadows, jitter, vignette, photos, meshes)";
      }
    }
  }
  o.path.seed = o.world.seed;
  SCAL3R_THROW_CHECK(o.Check()) << spec << ": invalid synthetic-sequence options";
  return o;
}

namespace {
const SynthOptions& Checked(const SynthOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid SynthOptions";
  return options;
}
}  // namespace

SynthSequence::SynthSequence(const SynthOptions& options)
    : options_(Checked(options)),
      world_(BuildWorld(options.world)),
      path_(world_, [&] {
        CameraPathOptions p = options.path;
        p.seed = options.world.seed;
        return p;
      }()) {
  intrinsics_.width = options.width;
  intrinsics_.height = options.height;
  intrinsics_.fx = intrinsics_.fy = 0.5 * options.width / std::tan(0.5 * options.hfov_deg * M_PI / 180.0);
  intrinsics_.cx = 0.5 * (options.width - 1);
  intrinsics_.cy = 0.5 * (options.height - 1);
  revisits_ = path_.Revisits();
}

SynthSequence::~SynthSequence() = default;

GlRenderer& SynthSequence::renderer() {
  if (!renderer_) {
    RendererOptions ro;
    ro.shadows = options_.shadows;
    renderer_ = std::make_unique<GlRenderer>(world_.scene, ro);
  }
  return *renderer_;
}

const std::string& SynthSequence::gl_description() { return renderer().gl_description(); }

Trajectory SynthSequence::GroundTruth() const {
  Trajectory t;
  for (int64_t i = 0; i < size(); ++i) {
    t.timestamps_s.push_back(path_.timestamp_s(i));
    t.world_from_cam.push_back(path_.world_from_cam(i));
  }
  return t;
}

RenderedFrame SynthSequence::RenderClean(int64_t i) {
  SCAL3R_THROW_CHECK(i >= 0 && i < size()) << "frame " << i << " out of range (0.." << size() - 1 << ")";
  return renderer().Render(intrinsics_, path_.world_from_cam(i));
}

SynthFrame SynthSequence::Render(int64_t i) {
  SCAL3R_THROW_CHECK(i >= 0 && i < size()) << "frame " << i << " out of range (0.." << size() - 1 << ")";
  const double t = path_.timestamp_s(i);
  const uint64_t seed = options_.world.seed;
  FrameLook look;
  if (options_.photometric_jitter) {
    look.exposure = static_cast<float>(1.0 + 0.15 * Drift(seed, 0, t));
    for (int c = 0; c < 3; ++c) look.white_balance[c] = static_cast<float>(1.0 + 0.04 * Drift(seed, 1 + c, t));
  }
  if (options_.vignetting) look.vignette = 0.35f;
  RenderedFrame frame = renderer().Render(intrinsics_, path_.world_from_cam(i), look);
  const size_t pixels = frame.rgb.size();
  if (options_.motion_blur_samples > 1) {
    // The shutter is open for half the frame interval, ending at the frame's time.
    std::vector<float> sum(frame.rgb.begin(), frame.rgb.end());
    const int n = options_.motion_blur_samples;
    for (int k = 1; k < n; ++k) {
      const double tk = t - 0.5 / path_.fps() * k / (n - 1);
      const RenderedFrame sub = renderer().Render(intrinsics_, path_.PoseAt(tk), look);
      for (size_t p = 0; p < pixels; ++p) sum[p] += sub.rgb[p];
    }
    for (size_t p = 0; p < pixels; ++p) frame.rgb[p] = static_cast<uint8_t>(std::lround(sum[p] / n));
  }
  if (options_.noise_sigma > 0) {
    // Approximately Gaussian (Irwin-Hall: the sum of four 16-bit uniforms of one 64-bit draw,
    // unit variance, bounded at 3.46 sigma): a tenth of the cost of Box-Muller per sub-pixel.
    SplitMix64 rng(HashCombine(HashCombine(seed, 0x4015E), static_cast<uint64_t>(i)));
    const float scale = static_cast<float>(options_.noise_sigma * std::sqrt(3.0) / 65536.0);
    for (size_t p = 0; p < pixels; ++p) {
      const uint64_t r = rng.Next();
      const float sum = static_cast<float>((r & 0xFFFF) + ((r >> 16) & 0xFFFF) + ((r >> 32) & 0xFFFF) + (r >> 48)) - 131070.0f;
      const float v = static_cast<float>(frame.rgb[p]) + scale * sum;
      frame.rgb[p] = static_cast<uint8_t>(std::clamp(v + 0.5f, 0.0f, 255.0f));
    }
  }
  SynthFrame out;
  out.index = i;
  out.timestamp_s = t;
  out.image.width = frame.width;
  out.image.height = frame.height;
  out.image.pixels = std::move(frame.rgb);
  out.depth = std::move(frame.depth);
  out.world_from_cam = path_.world_from_cam(i);
  return out;
}

void WriteSynthGroundTruth(const SynthSequence& s, const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  const Intrinsics& K = s.intrinsics();
  WriteFileAtomically(dir / "intrinsics.txt", FormatDouble(K.fx) + " " + FormatDouble(K.fy) + " " + FormatDouble(K.cx) +
                                                  " " + FormatDouble(K.cy) + " " + std::to_string(K.width) + " " +
                                                  std::to_string(K.height) + "\n");
  std::string revisits = "# i j: frames that see the same place (0-based frame indices)\n";
  for (const auto& [i, j] : s.revisits()) revisits += std::to_string(i) + " " + std::to_string(j) + "\n";
  WriteFileAtomically(dir / "revisits.txt", revisits);
  nlohmann::ordered_json j = SynthOptionsToJson(s.options());
  j["route"] = s.path().route();
  j["intrinsics"] = {K.fx, K.fy, K.cx, K.cy, K.width, K.height};
  j["route_length_m"] = s.path().lap_length_m();
  j["revisit_pairs"] = s.revisits().size();
  j["triangles"] = s.world().scene.triangles();
  j["photo_files"] = s.world().photo_files;
  j["furniture_models"] = s.world().furniture_models;
  WriteFileAtomically(dir / "world.json", j.dump(2) + "\n");
}

namespace {

// A 16-bit depth PNG: depth (metres, row-major width x height) x units_per_metre, rounded; 0 where
// nothing was hit (depth <= 0) or where the value would exceed max_value.
void WriteDepthPng16(const std::filesystem::path& path, const std::vector<float>& depth, int width, int height,
                     double units_per_metre, double max_value) {
  cv::Mat depth16(height, width, CV_16UC1);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      const float d = depth[static_cast<size_t>(y) * width + x];
      const double scaled = d > 0 ? std::round(d * units_per_metre) : 0.0;
      depth16.at<uint16_t>(y, x) = scaled > 0 && scaled <= max_value ? static_cast<uint16_t>(scaled) : 0;
    }
  }
  SCAL3R_THROW_CHECK(cv::imwrite(path.string(), depth16)) << path.string() << ": cannot write";
}

}  // namespace

void WriteSynthDataset(const SynthOptions& options, const std::filesystem::path& dir,
                       const std::function<void(int64_t, int64_t)>& progress) {
  SynthSequence s(options);
  s.gl_description();  // creates the renderer: without EGL/GL nothing is written
  std::filesystem::create_directories(dir);
  const std::string& layout = options.layout;
  const int64_t n = s.size();
  std::string rgb_list, depth_list, tartan_poses;
  if (layout == "tum") {
    std::filesystem::create_directories(dir / "rgb");
    std::filesystem::create_directories(dir / "depth");
    rgb_list = "# color images\n# file: 'scal3r synth'\n# timestamp filename\n";
    depth_list = "# depth maps\n# file: 'scal3r synth'\n# timestamp filename\n";
  } else if (layout == "tartanair") {
    std::filesystem::create_directories(dir / "image_left");
    std::filesystem::create_directories(dir / "depth_left");
  } else if (layout == "7scenes") {
    // A folder named seq-NN joins its scene's test split (io/benchmark_datasets.h).
    const std::string name = dir.filename().string();
    if (name.size() > 4 && name.compare(0, 4, "seq-") == 0 &&
        std::all_of(name.begin() + 4, name.end(), [](unsigned char c) { return std::isdigit(c); })) {
      const std::filesystem::path split = dir.parent_path() / "TestSplit.txt";
      const std::string line = "sequence" + std::to_string(std::stoi(name.substr(4)));
      std::string lines = std::filesystem::exists(split) ? ReadFileToString(split) : std::string();
      if (("\n" + lines).find("\n" + line + "\n") == std::string::npos) {
        WriteFileAtomically(split, lines + line + "\n");
      }
    }
  } else {
    std::filesystem::create_directories(dir / "image_2");
  }
  WriteSynthGroundTruth(s, dir);
  // P: OpenCV camera axes -> TartanAir's NED body (x forward, y right, z down): cam = body * P.
  Eigen::Matrix4d P = Eigen::Matrix4d::Identity();
  P.topLeftCorner<3, 3>() << 0, 0, 1, 1, 0, 0, 0, 1, 0;
  const std::vector<int64_t> hw = {options.height, options.width};
  for (int64_t i = 0; i < n; ++i) {
    const SynthFrame f = s.Render(i);
    if (layout == "tum") {
      const std::string stamp = StampName(f.timestamp_s);
      WriteImageRgb(dir / "rgb" / (stamp + ".png"), f.image);
      WriteDepthPng16(dir / "depth" / (stamp + ".png"), f.depth, options.width, options.height, 5000.0, 65535.0);
      rgb_list += stamp + " rgb/" + stamp + ".png\n";
      depth_list += stamp + " depth/" + stamp + ".png\n";
    } else if (layout == "tartanair") {
      WriteImageRgb(dir / "image_left" / (Index6(i) + "_left.png"), f.image);
      std::vector<float> depth = f.depth;
      for (float& d : depth) {
        if (d < 0) d = 10000.0f;  // sky: TartanAir stores far values (the reader masks >= 1000)
      }
      WriteNpy(dir / "depth_left" / (Index6(i) + "_left_depth.npy"), hw, depth);
      const Eigen::Matrix4d body = f.world_from_cam * P.transpose();
      Eigen::Quaterniond q(Eigen::Matrix3d(body.topLeftCorner<3, 3>()));
      q.normalize();
      const double v[7] = {body(0, 3), body(1, 3), body(2, 3), q.x(), q.y(), q.z(), q.w()};
      for (int k = 0; k < 7; ++k) tartan_poses += (k ? " " : "") + FormatDouble(v[k]);
      tartan_poses += "\n";
    } else if (layout == "7scenes") {
      const std::string stem = "frame-" + Index6(i);
      WriteImageRgb(dir / (stem + ".color.png"), f.image);
      // Millimetres; 65535 is 7-Scenes' invalid value, so the largest kept is 65534.
      WriteDepthPng16(dir / (stem + ".depth.proj.png"), f.depth, options.width, options.height, 1000.0, 65534.0);
      WriteFileAtomically(dir / (stem + ".pose.txt"), FormatSevenScenesPose(f.world_from_cam));
    } else {
      WriteImageRgb(dir / "image_2" / (Index6(i) + ".png"), f.image);
    }
    if (progress) progress(i + 1, n);
  }
  const Trajectory gt = s.GroundTruth();
  if (layout == "tum") {
    WriteFileAtomically(dir / "rgb.txt", rgb_list);
    WriteFileAtomically(dir / "depth.txt", depth_list);
    WriteFileAtomically(dir / "groundtruth.txt", "# ground truth trajectory (camera-to-world, OpenCV camera axes)\n"
                                                 "# timestamp tx ty tz qx qy qz qw\n" +
                                                     FormatTumTrajectory(gt));
  } else if (layout == "tartanair") {
    WriteFileAtomically(dir / "pose_left.txt", tartan_poses);
  } else if (layout == "7scenes") {
    // The poses are per frame; intrinsics.txt (WriteSynthGroundTruth) replaces 7-Scenes' own.
  } else {
    WriteKittiTrajectory(dir / "poses.txt", gt);
    std::string times;
    for (int64_t i = 0; i < n; ++i) times += FormatDouble(gt.timestamps_s[static_cast<size_t>(i)]) + "\n";
    WriteFileAtomically(dir / "times.txt", times);
  }
}

namespace {

class SynthSource : public FrameSource {
 public:
  SynthSource(std::shared_ptr<SynthSequence> s, const FrameSourceOptions& o) : sequence_(std::move(s)), options_(o) {
    const int64_t n = sequence_->size();
    hint_ = (n + o.frame_interval - 1) / o.frame_interval;
    if (o.max_frames > 0) hint_ = std::min<int64_t>(hint_, o.max_frames);
  }
  std::optional<SourceFrame> Next() override {
    if (returned_ >= hint_) return std::nullopt;
    const int64_t i = returned_++ * options_.frame_interval;
    SynthFrame f = sequence_->Render(i);
    SourceFrame out;
    out.image = std::move(f.image);
    out.name = StampName(f.timestamp_s) + ".png";
    out.index = i;
    return out;
  }
  int64_t size_hint() const override { return hint_; }
  int64_t Skip(int64_t n) override {
    const int64_t skipped = std::min(hint_ - returned_, std::max<int64_t>(n, 0));
    returned_ += skipped;
    return skipped;
  }

 private:
  std::shared_ptr<SynthSequence> sequence_;
  FrameSourceOptions options_;
  int64_t hint_ = 0, returned_ = 0;
};

}  // namespace

std::unique_ptr<FrameSource> OpenSynthFrameSource(const std::string& spec, const FrameSourceOptions& options,
                                                  std::shared_ptr<SynthSequence>* sequence) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid FrameSourceOptions";
  auto s = std::make_shared<SynthSequence>(ParseSynthSpec(spec));
  if (sequence != nullptr) *sequence = s;
  return std::make_unique<SynthSource>(s, options);
}

}  // namespace render
}  // namespace scal3r
