// safetensors files: an 8-byte little-endian header length N, N bytes of JSON (starting with '{',
// possibly padded with spaces), then the data buffer. Each tensor entry has "dtype", "shape" and
// "data_offsets" [begin, end) relative to the buffer; "__metadata__" maps strings to strings.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "scal3r/io/checkpoint.h"
#include "scal3r/io/mapped_file.h"
#include "scal3r/io/tensor_view.h"

namespace scal3r {

// Largest accepted JSON header, in bytes.
constexpr uint64_t kMaxSafetensorsHeaderBytes = uint64_t{100} << 20;

// True when the bytes look like a safetensors file (header length, then '{').
bool LooksLikeSafetensors(const uint8_t* data, size_t size);

// Parses and validates the whole header: length within bounds and the file, valid JSON object,
// known dtypes, non-negative shapes, offsets inside the buffer with end - begin = numel * element
// size (overflow-checked), entries covering the buffer exactly (no overlap, no hole), and string
// metadata. Tensors come in header order. Throws scal3r::Error naming the file and the entry.
Checkpoint ReadSafetensors(std::shared_ptr<const MappedFile> file);

struct SafetensorsEntry {
  std::string name;
  TensorView view;  // any strides; written contiguously
};

// Writes `entries` (names unique, not "__metadata__") and string `metadata` to `path`: header
// padded with spaces to a multiple of 8 bytes, data in entry order. The data is streamed, so a
// multi-GB file needs no more memory than its largest non-contiguous tensor. The file is
// replaced atomically; on error an existing file is left untouched.
void WriteSafetensors(const std::filesystem::path& path,
                      const std::vector<SafetensorsEntry>& entries,
                      const std::vector<std::pair<std::string, std::string>>& metadata);

}  // namespace scal3r
