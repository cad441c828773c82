// Synthetic sequences with exact ground truth (`scal3r synth`): a seeded world, a camera path that
// laps a route, and per-frame RGB + metric depth rendered offscreen, with cheap photometric realism
// (exposure and white-balance drift, vignetting, sensor noise, optional motion blur). Written in the
// TartanAir, TUM RGB-D, KITTI or 7-Scenes layout, or streamed into `scal3r run` as `synth:...` input.
// Everything follows from SynthOptions, which world.json records: a folder regenerates bit for bit.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "scal3r/io/frame_source.h"
#include "scal3r/io/trajectory.h"
#include "scal3r/render/camera_path.h"
#include "scal3r/render/gl_renderer.h"
#include "scal3r/render/world.h"

namespace scal3r {
namespace render {

struct SynthOptions {
  WorldOptions world;
  CameraPathOptions path;  // path.seed follows world.seed
  int width = 320, height = 240;
  double hfov_deg = 75.0;  // fx = fy from the horizontal field of view; cx, cy at the image centre
  // Realism switches.
  bool shadows = true;
  bool photometric_jitter = true;  // exposure +-15 %, white balance +-4 %, drifting smoothly
  bool vignetting = true;
  double noise_sigma = 2.0;        // Gaussian sensor noise, in 8-bit levels (0: off)
  int motion_blur_samples = 0;     // >1: average this many renders over half the frame interval
  // tartanair, tum, kitti, 7scenes (for WriteSynthDataset; 7scenes: one sequence folder, which
  // joins its parent's TestSplit.txt when it is named seq-NN, with intrinsics.txt for the reader).
  std::string layout = "tum";

  bool Check() const;
};

nlohmann::ordered_json SynthOptionsToJson(const SynthOptions& options);
// Throws scal3r::Error naming `what` and the key for a bad or unknown key.
SynthOptions SynthOptionsFromJson(const nlohmann::json& json, const std::string& what);
// "synth:indoor?seed=3&frames=1000&size=320x240&route=ring&fps=30&speed=0.8&hfov=75&noise=2&
// blur=0&shadows=1&jitter=1&vignette=1&photos=1" (every key optional). Throws naming the key.
SynthOptions ParseSynthSpec(const std::string& spec);
bool IsSynthSpec(const std::string& input);  // starts with "synth:"

struct SynthFrame {
  int64_t index = 0;
  double timestamp_s = 0;
  RgbImage image;
  std::vector<float> depth;  // [H, W] metres along the optical axis; -1 sky
  Eigen::Matrix4d world_from_cam = Eigen::Matrix4d::Identity();
};

class SynthSequence {
 public:
  // Builds the world and the path (throws scal3r::Error for bad options); the renderer (EGL) is
  // created on the first Render.
  explicit SynthSequence(const SynthOptions& options);
  ~SynthSequence();

  const SynthOptions& options() const { return options_; }
  const World& world() const { return world_; }
  const CameraPath& path() const { return path_; }
  const Intrinsics& intrinsics() const { return intrinsics_; }
  int64_t size() const { return path_.size(); }
  Trajectory GroundTruth() const;  // timestamps and world_from_cam of every frame
  const std::vector<std::pair<int64_t, int64_t>>& revisits() const { return revisits_; }
  // Renders frame i (any order; the result depends on i only).
  SynthFrame Render(int64_t i);
  // Renders the clean frame: no noise, no jitter, no vignetting, no blur (tests).
  RenderedFrame RenderClean(int64_t i);
  const std::string& gl_description();

 private:
  GlRenderer& renderer();
  SynthOptions options_;
  World world_;
  CameraPath path_;
  Intrinsics intrinsics_;
  std::vector<std::pair<int64_t, int64_t>> revisits_;
  std::unique_ptr<GlRenderer> renderer_;
};

// intrinsics.txt ("fx fy cx cy width height"), revisits.txt ("i j" per line), world.json.
void WriteSynthGroundTruth(const SynthSequence& sequence, const std::filesystem::path& dir);

// The whole dataset in options.layout under `dir`; `progress(done, total)` after each frame.
void WriteSynthDataset(const SynthOptions& options, const std::filesystem::path& dir,
                       const std::function<void(int64_t, int64_t)>& progress = nullptr);

// Frames of a `synth:` spec as a FrameSource (names "<timestamp>.png", as the TUM layout's).
std::unique_ptr<FrameSource> OpenSynthFrameSource(const std::string& spec, const FrameSourceOptions& options,
                                                  std::shared_ptr<SynthSequence>* sequence = nullptr);

}  // namespace render
}  // namespace scal3r
