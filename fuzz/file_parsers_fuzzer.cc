// libFuzzer targets for the file readers, one executable per reader (SCAL3R_FUZZ_READER picks
// it; fuzz/CMakeLists.txt): arbitrary bytes written to a file in /dev/shm and read back. A reader
// may only throw scal3r::Error; anything else (a crash, a sanitizer report, another exception)
// is a finding. COLMAP models are three files: the input is split at the first two "\n@@\n"
// (text) or "@@@@" (binary) markers into cameras, images, points3D.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "scal3r/io/camera_intrinsics.h"
#include "scal3r/io/colmap_model.h"
#include "scal3r/io/g2o_io.h"
#include "scal3r/io/npy.h"
#include "scal3r/io/ply_writer.h"
#include "scal3r/io/run_cameras.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/logging.h"

namespace {

const std::filesystem::path& Dir() {
  static const std::filesystem::path dir = [] {
    const std::filesystem::path d = std::filesystem::path("/dev/shm") / ("scal3r_fuzz_" + std::to_string(getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

std::filesystem::path Write(const std::string& name, const std::string& bytes) {
  const std::filesystem::path path = Dir() / name;
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return path;
}

void WriteColmap(const std::string& bytes, const std::string& marker, const std::string& ext) {
  std::string parts[3];
  size_t start = 0;
  for (int i = 0; i < 3; ++i) {
    const size_t at = i < 2 ? bytes.find(marker, start) : std::string::npos;
    parts[i] = bytes.substr(std::min(start, bytes.size()), at == std::string::npos ? std::string::npos : at - start);
    start = at == std::string::npos ? bytes.size() : at + marker.size();
  }
  Write("cameras" + ext, parts[0]);
  Write("images" + ext, parts[1]);
  Write("points3D" + ext, parts[2]);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  try {
#if SCAL3R_FUZZ_READER == 1
    (void)scal3r::ReadPly(Write("cloud.ply", bytes));
#elif SCAL3R_FUZZ_READER == 2
    (void)scal3r::ReadCameraCalibration(Write("calib.yaml", bytes));
#elif SCAL3R_FUZZ_READER == 3
    (void)scal3r::ReadNpy(Write("array.npy", bytes));
#elif SCAL3R_FUZZ_READER == 4
    (void)scal3r::ReadNpz(Write("arrays.npz", bytes));
#elif SCAL3R_FUZZ_READER == 5
    (void)scal3r::ReadTumTrajectory(Write("t.tum", bytes));
#elif SCAL3R_FUZZ_READER == 6
    (void)scal3r::ReadKittiTrajectory(Write("t.kitti", bytes));
#elif SCAL3R_FUZZ_READER == 7
    (void)scal3r::ReadEurocTrajectory(Write("t.csv", bytes));
#elif SCAL3R_FUZZ_READER == 8
    (void)scal3r::ReadG2o(Write("graph.g2o", bytes));
#elif SCAL3R_FUZZ_READER == 9
    WriteColmap(bytes, "\n@@\n", ".txt");
    (void)scal3r::ReadColmapText(Dir());
#elif SCAL3R_FUZZ_READER == 10
    WriteColmap(bytes, "@@@@", ".bin");
    (void)scal3r::ReadColmapBinary(Dir());
#elif SCAL3R_FUZZ_READER == 11
    (void)scal3r::ReadRunCameras(Write("cameras.json", bytes));
#else
#error "SCAL3R_FUZZ_READER: 1 .. 11"
#endif
  } catch (const scal3r::Error&) {
  }
  return 0;
}
