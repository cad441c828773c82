// scal3r bench synth: frames/s of the offscreen renderer per world and image size (colour + depth
// read back; clean renders and full frames with noise/jitter/vignetting), against a baseline
// measured in the same run: the same renderer drawing a scene of two triangles (clear, sky pass,
// read-back: the fixed cost of a frame).
#include <cstdio>
#include <vector>

#include <nlohmann/json.hpp>

#include "scal3r/exe/bench_synth.h"
#include "scal3r/exe/command.h"
#include "scal3r/render/synth.h"
#include "scal3r/render/textures.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/string_util.h"

namespace scal3r {

int BenchSynth(const BenchSynthOptions& options) {
  nlohmann::ordered_json results = nlohmann::ordered_json::array();
  std::string gl;
  std::printf("scal3r bench synth: frames/s with colour + depth read back\n");
  std::printf("%-8s %-9s %9s %10s %10s %12s %10s\n", "world", "size", "triangles", "clean/s", "full/s", "baseline/s",
              "clean/base");
  for (const std::string& size : SplitString(options.sizes, ',')) {
    if (size.empty()) continue;
    int w = 0, h = 0;
    SCAL3R_THROW_CHECK(ParseWxH(size, &w, &h)) << "--sizes: '" << size << "' is not WxH";
    const int frames = options.frames > 0 ? options.frames : (w * h < 200000 ? 300 : 60);
    // Baseline: two triangles far away.
    render::Scene tiny;
    render::SceneBuilder(&tiny).AddQuad({100, -1, -1}, {100, 1, -1}, {100, 1, 1}, {100, -1, 1}, 0, 1.0f);
    tiny.textures.push_back(render::MakeProceduralTexture(render::ProceduralTexture::kBrick, 256, 1, 0.0f));
    render::GlRenderer base_renderer(tiny, render::RendererOptions{});
    render::Intrinsics K;
    K.width = w;
    K.height = h;
    K.fx = K.fy = 0.6 * w;
    K.cx = 0.5 * (w - 1);
    K.cy = 0.5 * (h - 1);
    for (int i = 0; i < 5; ++i) base_renderer.Render(K, Eigen::Matrix4d::Identity());
    Timer timer;
    for (int i = 0; i < frames; ++i) base_renderer.Render(K, Eigen::Matrix4d::Identity());
    const double base_fps = frames / timer.ElapsedSeconds();
    for (const std::string& world : SplitString(options.worlds, ',')) {
      if (world.empty()) continue;
      render::SynthOptions o;
      o.world.kind = world;
      o.world.seed = 1;
      o.path.seed = 1;
      o.path.frames = frames + 5;
      o.width = w;
      o.height = h;
      render::SynthSequence s(o);
      gl = s.gl_description();
      for (int i = 0; i < 5; ++i) s.RenderClean(i);
      timer.Restart();
      for (int i = 5; i < frames + 5; ++i) s.RenderClean(i);
      const double clean_fps = frames / timer.ElapsedSeconds();
      timer.Restart();
      for (int i = 5; i < frames + 5; ++i) s.Render(i);
      const double full_fps = frames / timer.ElapsedSeconds();
      std::printf("%-8s %-9s %9zu %10.1f %10.1f %12.1f %10.3f\n", world.c_str(), size.c_str(), s.world().scene.triangles(),
                  clean_fps, full_fps, base_fps, clean_fps / base_fps);
      results.push_back({{"world", world}, {"size", size}, {"frames", frames}, {"triangles", s.world().scene.triangles()},
                         {"clean_fps", clean_fps}, {"full_fps", full_fps}, {"baseline_fps", base_fps}});
    }
  }
  std::printf("GL: %s\n", gl.c_str());
  if (!options.json.empty()) {
    nlohmann::ordered_json j;
    j["gl"] = gl;
    j["results"] = results;
    WriteFileAtomically(options.json, j.dump(2) + "\n");
  }
  return kExitSuccess;
}

}  // namespace scal3r
