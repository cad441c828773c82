// scal3r synth: renders a synthetic sequence with exact ground truth into a dataset folder
// (TartanAir, TUM RGB-D or KITTI layout). scal3r bench synth: rendering throughput.
#include <cstdio>
#include <fstream>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "scal3r/exe/command.h"
#include "scal3r/render/synth.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/string_util.h"

namespace scal3r {

int RunSynth(int argc, char** argv) {
  CLI::App app("Render a synthetic sequence (RGB, metric depth, intrinsics, poses, revisits) offscreen.",
               "scal3r synth");
  render::SynthOptions o;
  std::string size = std::to_string(o.width) + "x" + std::to_string(o.height), out, config;
  bool no_shadows = false, no_jitter = false, no_vignette = false, procedural = false, no_meshes = false;
  app.add_option("--world", o.world.kind, "indoor (rooms, doors, furniture) or outdoor (street blocks)")
      ->check(CLI::IsMember({"indoor", "outdoor"}))->capture_default_str();
  app.add_option("--seed", o.world.seed, "World and path seed (same seed: identical frames)")->capture_default_str();
  app.add_option("--frames", o.path.frames, "Number of frames (the route is lapped as often as needed)")->capture_default_str();
  app.add_option("--size", size, "Image size WxH")->capture_default_str();
  app.add_option("--layout", o.layout, "tartanair, tum, kitti or 7scenes (a folder named <scene>/seq-NN joins the "
                 "scene's TestSplit.txt, for scal3r benchmark --dataset 7scenes)")
      ->check(CLI::IsMember({"tartanair", "tum", "kitti", "7scenes"}))->capture_default_str();
  app.add_option("--out", out, "Output folder")->required();
  app.add_option("--route", o.path.route, "indoor: ring; outdoor: figure8 (default), loop");
  app.add_option("--fps", o.path.fps, "Frame rate (default: 30 indoor, 10 outdoor)");
  app.add_option("--speed", o.path.speed_mps, "Speed in m/s (default: 0.8 indoor, 8 outdoor)");
  app.add_option("--hfov", o.hfov_deg, "Horizontal field of view in degrees")->capture_default_str();
  app.add_option("--wobble", o.path.wobble, "Scale of the hand-held / car wobble (0: none)")->capture_default_str();
  app.add_option("--noise", o.noise_sigma, "Sensor noise sigma in 8-bit levels (0: off)")->capture_default_str();
  app.add_option("--motion-blur", o.motion_blur_samples, "Renders averaged per frame (0: off)")->capture_default_str();
  app.add_flag("--no-shadows", no_shadows, "No sun shadow map");
  app.add_flag("--no-jitter", no_jitter, "No exposure / white-balance drift");
  app.add_flag("--no-vignette", no_vignette, "No vignetting");
  app.add_flag("--procedural-textures", procedural, "Procedural textures only (no photographs from packages)");
  app.add_flag("--no-furniture-meshes", no_meshes, "Indoor furniture of boxes only (no sweethome3d-furniture meshes)");
  app.add_option("--config", config, "Regenerate from a world.json (its options replace the flags above)");
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    if (!config.empty()) {
      std::ifstream in(config);
      SCAL3R_THROW_CHECK(in.good()) << config << ": cannot read";
      nlohmann::json j;
      try {
        j = nlohmann::json::parse(in);
      } catch (const nlohmann::json::exception& e) {
        SCAL3R_THROW() << config << ": not JSON (" << e.what() << ")";
      }
      o = render::SynthOptionsFromJson(j, config);
    } else {
      SCAL3R_THROW_CHECK(ParseWxH(size, &o.width, &o.height)) << "--size must be WxH (got '" << size << "')";
      o.path.seed = o.world.seed;
      o.shadows = !no_shadows;
      o.photometric_jitter = !no_jitter;
      o.vignetting = !no_vignette;
      o.world.photo_textures = !procedural;
      o.world.furniture_meshes = !no_meshes;
    }
    const Timer timer;
    ProgressLine progress("scal3r synth", 50);
    render::WriteSynthDataset(o, out, [&](int64_t done, int64_t total) { progress.Update(done, total); });
    std::printf("wrote %lld frames of %dx%d (%s world, seed %llu, %s layout) to %s in %.1f s\n",
                static_cast<long long>(o.path.frames), o.width, o.height, o.world.kind.c_str(),
                static_cast<unsigned long long>(o.world.seed), o.layout.c_str(), out.c_str(), timer.ElapsedSeconds());
    return kExitSuccess;
  });
}

}  // namespace scal3r
