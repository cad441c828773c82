#include "scal3r/io/zip_archive.h"

#include <algorithm>
#include <cstring>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

constexpr uint32_t kLocalHeader = 0x04034b50;
constexpr uint32_t kCentralHeader = 0x02014b50;
constexpr uint32_t kEndOfCentralDirectory = 0x06054b50;
constexpr uint32_t kZip64Locator = 0x07064b50;
constexpr uint32_t kZip64End = 0x06064b50;

// Bounds-checked little-endian reads from the file.
class Reader {
 public:
  Reader(const MappedFile& file) : file_(file) {}

  void Need(uint64_t offset, uint64_t length, const char* what) const {
    SCAL3R_THROW_CHECK(offset <= file_.size() && length <= file_.size() - offset)
        << file_.name() << ": corrupt zip archive: " << what << " at offset " << offset
        << " runs past the end of the file (" << file_.size() << " bytes)";
  }
  uint16_t U16(uint64_t offset) const {
    Need(offset, 2, "field");
    const uint8_t* p = file_.data() + offset;
    return static_cast<uint16_t>(p[0] | (p[1] << 8));
  }
  uint32_t U32(uint64_t offset) const {
    Need(offset, 4, "field");
    const uint8_t* p = file_.data() + offset;
    return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
           (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
  }
  uint64_t U64(uint64_t offset) const {
    return static_cast<uint64_t>(U32(offset)) | (static_cast<uint64_t>(U32(offset + 4)) << 32);
  }

 private:
  const MappedFile& file_;
};

}  // namespace

bool ZipArchive::LooksLikeZip(const uint8_t* data, size_t size) {
  return size >= 4 && data[0] == 'P' && data[1] == 'K' && data[2] == 3 && data[3] == 4;
}

ZipArchive::ZipArchive(std::shared_ptr<const MappedFile> file) : file_(std::move(file)) {
  const MappedFile& f = *file_;
  const Reader r(f);
  const std::string& name = f.name();
  SCAL3R_THROW_CHECK(f.size() >= 22) << name << ": not a zip archive (too short)";

  // The end-of-central-directory record is in the last 22 + 65535 bytes.
  const uint64_t search_start = f.size() > 22 + 65535 ? f.size() - 22 - 65535 : 0;
  uint64_t eocd = 0;
  bool found = false;
  for (uint64_t pos = f.size() - 22 + 1; pos-- > search_start;) {
    if (r.U32(pos) == kEndOfCentralDirectory) {
      eocd = pos;
      found = true;
      break;
    }
  }
  SCAL3R_THROW_CHECK(found) << name
                            << ": corrupt zip archive: no end-of-central-directory record "
                               "(truncated file?)";
  uint64_t num_entries = r.U16(eocd + 10);
  uint64_t directory_size = r.U32(eocd + 12);
  uint64_t directory_offset = r.U32(eocd + 16);

  // ZIP64: a locator right before the EOCD points at the ZIP64 end record.
  if (eocd >= 20 && r.U32(eocd - 20) == kZip64Locator) {
    const uint64_t end64 = r.U64(eocd - 20 + 8);
    SCAL3R_THROW_CHECK(r.U32(end64) == kZip64End)
        << name << ": corrupt zip archive: bad ZIP64 end record";
    num_entries = r.U64(end64 + 32);
    directory_size = r.U64(end64 + 40);
    directory_offset = r.U64(end64 + 48);
  }
  r.Need(directory_offset, directory_size, "central directory");
  // Each central header is at least 46 bytes; a count beyond that is corrupt.
  SCAL3R_THROW_CHECK(num_entries <= directory_size / 46 + 1)
      << name << ": corrupt zip archive: " << num_entries << " entries in a "
      << directory_size << "-byte directory";

  uint64_t pos = directory_offset;
  records_.reserve(static_cast<size_t>(num_entries));
  for (uint64_t k = 0; k < num_entries; ++k) {
    SCAL3R_THROW_CHECK(r.U32(pos) == kCentralHeader)
        << name << ": corrupt zip archive: bad central directory entry " << k;
    ZipRecord record;
    record.compression = r.U16(pos + 10);
    uint64_t compressed_size = r.U32(pos + 20);
    uint64_t size = r.U32(pos + 24);
    const uint16_t name_length = r.U16(pos + 28);
    const uint16_t extra_length = r.U16(pos + 30);
    const uint16_t comment_length = r.U16(pos + 32);
    uint64_t local_offset = r.U32(pos + 42);
    r.Need(pos + 46, name_length, "entry name");
    record.name.assign(reinterpret_cast<const char*>(f.data() + pos + 46), name_length);
    // ZIP64 extended information: the fields that are 0xffffffff in the header, in order.
    uint64_t extra = pos + 46 + name_length;
    const uint64_t extra_end = extra + extra_length;
    r.Need(extra, extra_length, "extra field");
    while (extra + 4 <= extra_end) {
      const uint16_t id = r.U16(extra);
      const uint16_t length = r.U16(extra + 2);
      SCAL3R_THROW_CHECK(extra + 4 + length <= extra_end)
          << name << ": corrupt zip archive: bad extra field in " << record.name;
      if (id == 0x0001) {
        uint64_t field = extra + 4;
        const uint64_t field_end = field + length;
        const auto take = [&](uint64_t* value) {
          if (*value == 0xffffffffu) {
            SCAL3R_THROW_CHECK(field + 8 <= field_end)
                << name << ": corrupt zip archive: short ZIP64 field in " << record.name;
            *value = r.U64(field);
            field += 8;
          }
        };
        take(&size);
        take(&compressed_size);
        take(&local_offset);
      }
      extra += 4 + length;
    }
    // The data starts after the local header, whose extra field (torch's alignment padding) may
    // differ from the central one.
    SCAL3R_THROW_CHECK(r.U32(local_offset) == kLocalHeader)
        << name << ": corrupt zip archive: bad local header for " << record.name;
    const uint16_t local_name_length = r.U16(local_offset + 26);
    const uint16_t local_extra_length = r.U16(local_offset + 28);
    record.data_offset = local_offset + 30 + local_name_length + local_extra_length;
    record.size = record.compression == 0 ? size : compressed_size;
    r.Need(record.data_offset, record.size, ("data of " + record.name).c_str());
    records_.push_back(std::move(record));
    pos += 46 + name_length + extra_length + comment_length;
  }
}

const ZipRecord* ZipArchive::Find(const std::string& name) const {
  for (const ZipRecord& record : records_) {
    if (record.name == name) return &record;
  }
  return nullptr;
}

const uint8_t* ZipArchive::Data(const ZipRecord& record) const {
  SCAL3R_THROW_CHECK(record.compression == 0)
      << file_->name() << ": zip record " << record.name << " is compressed (method "
      << record.compression << "); only stored records, as torch.save writes them, are supported";
  return file_->data() + record.data_offset;
}

}  // namespace scal3r
