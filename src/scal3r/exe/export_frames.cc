// scal3r export-frames: writes the frames of a tensor file (e.g. a fixture's sequence.pth, frames
// as [N, 1, 3, H, W] or [N, 3, H, W] in [-1, 1]) as PNG images, to run `scal3r run` on them.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>

#include "scal3r/exe/command.h"
#include "scal3r/io/checkpoint.h"
#include "scal3r/io/image_preprocess.h"
#include "scal3r/util/logging.h"

namespace scal3r {

int RunExportFrames(int argc, char** argv) {
  CLI::App app("Write the frames of a tensor file ([-1, 1] images) as PNG files.", "scal3r export-frames");
  std::string input, key = "frames", out;
  app.add_option("--input", input, "Checkpoint-like file holding the frames (.pth, .safetensors)")->required();
  app.add_option("--key", key, "Tensor key")->capture_default_str();
  app.add_option("--out", out, "Output folder")->required();
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    const Checkpoint file = LoadCheckpoint(input);
    const CheckpointTensor* frames = file.FindTensor(key);
    SCAL3R_THROW_CHECK(frames != nullptr) << input << ": no tensor '" << key << "'";
    const TensorView& v = frames->view;
    SCAL3R_THROW_CHECK((v.dim() == 5 && v.shape[1] == 1 && v.shape[2] == 3) || (v.dim() == 4 && v.shape[1] == 3))
        << input << ": '" << key << "' must be [N, 1, 3, H, W] or [N, 3, H, W] (got " << v.dim() << " dimensions)";
    const int64_t n = v.shape[0], h = v.shape[v.dim() - 2], w = v.shape[v.dim() - 1];
    std::filesystem::create_directories(out);
    for (int64_t i = 0; i < n; ++i) {
      RgbImage image;
      image.width = static_cast<int>(w);
      image.height = static_cast<int>(h);
      image.pixels.resize(static_cast<size_t>(w * h * 3));
      for (int64_t c = 0; c < 3; ++c) {
        for (int64_t k = 0; k < h * w; ++k) {
          const double x = v.ElementAsDouble(((i * 3 + c) * h * w) + k);
          image.pixels[static_cast<size_t>(k * 3 + c)] =
              static_cast<uint8_t>(std::clamp(std::lround((x * 0.5 + 0.5) * 255.0), 0L, 255L));
        }
      }
      char name[32];
      std::snprintf(name, sizeof(name), "%06lld.png", static_cast<long long>(i));
      WriteImageRgb(std::filesystem::path(out) / name, image);
    }
    std::printf("wrote %lld frames of %lldx%lld to %s\n", static_cast<long long>(n), static_cast<long long>(w),
                static_cast<long long>(h), out.c_str());
    return kExitSuccess;
  });
}

}  // namespace scal3r
