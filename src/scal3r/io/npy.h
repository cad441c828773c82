// NumPy .npy arrays (format 1.0/2.0/3.0): float32, float16 (read as float32), float64, uint8,
// C or Fortran order. Used for TartanAir depth maps and the per-frame maps `scal3r run` writes.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace scal3r {

struct NpyArray {
  std::vector<int64_t> shape;
  std::vector<float> values;  // row-major (C order) after reading
};

// Reads `path`; Fortran-ordered arrays are transposed to row-major. Throws scal3r::Error naming
// the file for a bad magic, header, dtype or size.
NpyArray ReadNpy(const std::filesystem::path& path);
// The same for the bytes of a .npy file; `what` names it in errors.
NpyArray ParseNpy(const std::string& bytes, const std::string& what);
// Every array of a .npz archive (np.savez: stored zip members "<name>.npy"), by name without ".npy".
std::map<std::string, NpyArray> ReadNpz(const std::filesystem::path& path);

// Writes a row-major float32 array (format 1.0, little endian), atomically.
void WriteNpy(const std::filesystem::path& path, const std::vector<int64_t>& shape, const std::vector<float>& values);

// The bytes of a .npy file (format 1.0) of a row-major array in float32, or float64 when `float64`.
std::string FormatNpy(const std::vector<int64_t>& shape, const std::vector<double>& values, bool float64);

// Writes `arrays` (name -> bytes of a .npy file, e.g. from FormatNpy) as an uncompressed .npz, the
// layout of np.savez (stored zip members "<name>.npy" with their CRC-32), atomically.
void WriteNpz(const std::filesystem::path& path, const std::map<std::string, std::string>& arrays);

}  // namespace scal3r
