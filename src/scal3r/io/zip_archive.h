// A reader for the uncompressed ("stored") zip archives that torch.save writes (torch >= 1.6),
// over a memory-mapped file. Every offset and size is checked against the file, so a truncated
// or corrupt archive is an error, never an out-of-bounds read. ZIP64 records are understood.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "scal3r/io/mapped_file.h"

namespace scal3r {

struct ZipRecord {
  std::string name;
  uint64_t data_offset = 0;  // from the local header (torch pads it to 64 bytes)
  uint64_t size = 0;
  uint16_t compression = 0;  // 0 = stored
};

class ZipArchive {
 public:
  // Parses the central directory of `file`. Throws scal3r::Error naming the file and the problem.
  explicit ZipArchive(std::shared_ptr<const MappedFile> file);

  const std::vector<ZipRecord>& records() const { return records_; }
  // The record called `name`, or nullptr.
  const ZipRecord* Find(const std::string& name) const;
  // The bytes of a stored record (throws for compressed records).
  const uint8_t* Data(const ZipRecord& record) const;
  const std::shared_ptr<const MappedFile>& file() const { return file_; }

  // True when the bytes start with a zip local-file-header signature.
  static bool LooksLikeZip(const uint8_t* data, size_t size);

 private:
  std::shared_ptr<const MappedFile> file_;
  std::vector<ZipRecord> records_;
};

}  // namespace scal3r
