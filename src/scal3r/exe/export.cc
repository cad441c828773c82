// scal3r export colmap|nerfstudio RUN_DIR: a run folder as a COLMAP sparse model or a nerfstudio
// dataset (export/run_export.h).
#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "scal3r/exe/command.h"
#include "scal3r/export/run_export.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {

int RunExport(int argc, char** argv) {
  CLI::App app("Export a scal3r run folder for COLMAP (sparse model, .txt and .bin) or nerfstudio (transforms.json).",
               "scal3r export");
  std::string format, frames = "all", camera = "shared", voxel = "auto";
  ExportOptions o;
  app.add_option("format", format, "colmap or nerfstudio")->required()->check(CLI::IsMember({"colmap", "nerfstudio"}));
  app.add_option("run_dir", o.run_dir, "Output folder of scal3r run")->required();
  app.add_option("--images", o.images, "The run's input frames (default: the run's --input folder, or RUN_DIR/frames)");
  app.add_option("--out", o.out, "Output folder (default: RUN_DIR/<format>)");
  app.add_option("--frames", frames, "all or keyframes")->check(CLI::IsMember({"all", "keyframes"}))->capture_default_str();
  app.add_option("--camera", camera, "shared (one camera: calibration or the median estimate) or per-frame")
      ->check(CLI::IsMember({"shared", "per-frame"}))
      ->capture_default_str();
  app.add_option("--voxel", voxel, "Voxel grid of the points: a size in the cloud's units, 0 (off) or auto "
                                   "(1/512 of the cloud's extent)")
      ->capture_default_str();
  app.add_flag("--symlink", o.symlink_images, "Link the frames instead of copying them");
  app.add_flag("--overwrite", o.overwrite, "Replace an existing, non-empty output folder");
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    o.format = ExportFormatFromString(format);
    o.keyframes_only = frames == "keyframes";
    o.per_frame_cameras = camera == "per-frame";
    if (voxel == "auto") {
      o.voxel_size = -1;
    } else {
      char* end = nullptr;
      o.voxel_size = std::strtod(voxel.c_str(), &end);
      SCAL3R_THROW_CHECK(!voxel.empty() && end != nullptr && *end == '\0' && o.voxel_size >= 0)
          << "--voxel: expected a size >= 0 or auto, got '" << voxel << "'";
    }
    if (o.out.empty()) o.out = o.run_dir / format;
    if (o.images.empty()) {
      // The run's input folder (run.json), or the frames the run saved for a video / synth input.
      if (std::filesystem::is_directory(o.run_dir / "frames")) {
        o.images = o.run_dir / "frames";
      } else {
        const auto report = o.run_dir / "run.json";
        SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(report))
            << report.string() << ": not found; give the frames folder with --images";
        const nlohmann::json j = nlohmann::json::parse(ReadFileToString(report), nullptr, false);
        SCAL3R_THROW_CHECK(!j.is_discarded() && j.contains("options") && j["options"].contains("input"))
            << report.string() << ": no options.input; give the frames folder with --images";
        o.images = j["options"]["input"].get<std::string>();
        SCAL3R_THROW_CHECK(std::filesystem::is_directory(o.images))
            << o.images.string() << " (the run's input, " << report.string()
            << ") is not a folder; give the frames with --images";
      }
    }
    const ExportSummary s = ExportRun(o);
    std::printf("scal3r export %s: %lld images, %lld camera(s), %lld points (voxel %.4g) in %s\n", format.c_str(),
                static_cast<long long>(s.images), static_cast<long long>(s.cameras), static_cast<long long>(s.points),
                s.voxel_size, o.out.string().c_str());
    if (s.observations > 0) {
      std::printf("  tracks: %lld observations, mean reprojection error %.2f px\n",
                  static_cast<long long>(s.observations), s.mean_reprojection_error);
    }
    return kExitSuccess;
  });
}

}  // namespace scal3r
