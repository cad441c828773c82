#include "scal3r/io/safetensors.h"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <set>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

uint64_t ReadU64(const uint8_t* p) {
  uint64_t value = 0;
  for (int k = 7; k >= 0; --k) value = (value << 8) | p[k];
  return value;
}

bool MulNoOverflow(uint64_t a, uint64_t b, uint64_t* out) {
  if (a != 0 && b > std::numeric_limits<uint64_t>::max() / a) return false;
  *out = a * b;
  return true;
}

}  // namespace

bool LooksLikeSafetensors(const uint8_t* data, size_t size) {
  return size >= 9 && data[8] == '{';
}

Checkpoint ReadSafetensors(std::shared_ptr<const MappedFile> file) {
  const std::string& name = file->name();
  SCAL3R_THROW_CHECK(file->size() >= 8)
      << name << ": not a safetensors file (shorter than its 8-byte header length)";
  const uint64_t header_length = ReadU64(file->data());
  SCAL3R_THROW_CHECK(header_length <= kMaxSafetensorsHeaderBytes)
      << name << ": safetensors header length " << header_length << " exceeds the limit of "
      << kMaxSafetensorsHeaderBytes << " bytes";
  SCAL3R_THROW_CHECK(header_length <= file->size() - 8)
      << name << ": safetensors header length " << header_length << " exceeds file size "
      << file->size();
  const char* header = reinterpret_cast<const char*>(file->data() + 8);
  SCAL3R_THROW_CHECK(header_length >= 2 && header[0] == '{')
      << name << ": safetensors header does not start with '{'";
  nlohmann::ordered_json json;  // ordered: tensors come in header order
  try {
    json = nlohmann::ordered_json::parse(header, header + header_length);
  } catch (const nlohmann::ordered_json::exception& e) {
    SCAL3R_THROW() << name << ": safetensors header is not valid JSON: " << e.what();
  }
  SCAL3R_THROW_CHECK(json.is_object()) << name << ": safetensors header is not a JSON object";

  const uint64_t data_start = 8 + header_length;
  const uint64_t buffer_size = file->size() - data_start;
  const uint8_t* buffer = file->data() + data_start;

  Checkpoint checkpoint;
  checkpoint.format = CheckpointFormat::kSafetensors;
  checkpoint.file = file;
  struct Span {
    uint64_t begin, end;
    std::string name;
  };
  std::vector<Span> spans;
  for (const auto& [key, entry] : json.items()) {
    if (key == "__metadata__") {
      SCAL3R_THROW_CHECK(entry.is_object())
          << name << ": safetensors __metadata__ is not an object";
      for (const auto& [mkey, mvalue] : entry.items()) {
        SCAL3R_THROW_CHECK(mvalue.is_string())
            << name << ": safetensors __metadata__ value of '" << mkey << "' is not a string";
        checkpoint.metadata.emplace_back(mkey, mvalue.get<std::string>());
      }
      continue;
    }
    const std::string where = name + ": safetensors tensor '" + key + "'";
    SCAL3R_THROW_CHECK(entry.is_object()) << where << " is not an object";
    SCAL3R_THROW_CHECK(entry.contains("dtype") && entry["dtype"].is_string())
        << where << " has no dtype";
    SCAL3R_THROW_CHECK(entry.contains("shape") && entry["shape"].is_array())
        << where << " has no shape";
    SCAL3R_THROW_CHECK(entry.contains("data_offsets") && entry["data_offsets"].is_array() &&
                       entry["data_offsets"].size() == 2)
        << where << " has no data_offsets [begin, end]";
    TensorView view;
    const std::string tag = entry["dtype"].get<std::string>();
    SCAL3R_THROW_CHECK(DTypeFromSafetensorsTag(tag, &view.dtype))
        << where << " has unsupported dtype '" << tag << "'";
    uint64_t numel = 1;
    for (const auto& dim : entry["shape"]) {
      SCAL3R_THROW_CHECK(dim.is_number_unsigned() || (dim.is_number_integer() && dim.get<int64_t>() >= 0))
          << where << " has a shape entry that is not a non-negative integer";
      const uint64_t d = dim.get<uint64_t>();
      SCAL3R_THROW_CHECK(d <= uint64_t{std::numeric_limits<int64_t>::max()} &&
                         MulNoOverflow(numel, d, &numel))
          << where << ": element count overflows";
      view.shape.push_back(static_cast<int64_t>(d));
    }
    const auto& offsets = entry["data_offsets"];
    SCAL3R_THROW_CHECK(offsets[0].is_number_unsigned() && offsets[1].is_number_unsigned())
        << where << ": data_offsets are not non-negative integers";
    const uint64_t begin = offsets[0].get<uint64_t>();
    const uint64_t end = offsets[1].get<uint64_t>();
    SCAL3R_THROW_CHECK(begin <= end && end <= buffer_size)
        << where << ": data_offsets [" << begin << ", " << end << ") out of range for a "
        << buffer_size << "-byte buffer";
    uint64_t nbytes = 0;
    SCAL3R_THROW_CHECK(MulNoOverflow(numel, DTypeSize(view.dtype), &nbytes) && nbytes == end - begin)
        << where << ": size mismatch: shape needs " << nbytes << " bytes but data_offsets span "
        << (end - begin);
    view.strides = ContiguousStrides(view.shape);
    view.storage_offset = 0;
    view.storage_data = buffer + begin;
    view.storage_numel = static_cast<int64_t>(numel);
    view.owner = file;
    checkpoint.tensors.push_back({key, std::move(view)});
    spans.push_back({begin, end, key});
  }
  // The entries must tile the buffer: no overlaps, no holes.
  std::sort(spans.begin(), spans.end(), [](const Span& a, const Span& b) {
    return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
  });
  uint64_t covered = 0;
  for (const Span& span : spans) {
    SCAL3R_THROW_CHECK(span.begin >= covered)
        << name << ": safetensors tensor '" << span.name << "' overlaps the previous tensor (bytes "
        << span.begin << "-" << covered << ")";
    SCAL3R_THROW_CHECK(span.begin == covered)
        << name << ": safetensors data has a hole before tensor '" << span.name << "' (bytes "
        << covered << "-" << span.begin << ")";
    covered = span.end;
  }
  SCAL3R_THROW_CHECK(covered == buffer_size)
      << name << ": safetensors data buffer has " << (buffer_size - covered)
      << " bytes that no tensor covers";
  return checkpoint;
}

void WriteSafetensors(const std::filesystem::path& path,
                      const std::vector<SafetensorsEntry>& entries,
                      const std::vector<std::pair<std::string, std::string>>& metadata) {
  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  if (!metadata.empty()) {
    nlohmann::ordered_json meta = nlohmann::ordered_json::object();
    for (const auto& [key, value] : metadata) meta[key] = value;
    header["__metadata__"] = meta;
  }
  std::set<std::string> names;
  uint64_t offset = 0;
  for (const SafetensorsEntry& entry : entries) {
    SCAL3R_THROW_CHECK(entry.name != "__metadata__" && names.insert(entry.name).second)
        << "safetensors tensor name '" << entry.name << "' is reserved or used twice";
    entry.view.Validate("tensor '" + entry.name + "'");
    const uint64_t nbytes = static_cast<uint64_t>(entry.view.nbytes());
    nlohmann::ordered_json e;
    e["dtype"] = SafetensorsTag(entry.view.dtype);
    e["shape"] = entry.view.shape;
    e["data_offsets"] = {offset, offset + nbytes};
    header[entry.name] = e;
    offset += nbytes;
  }
  std::string text = header.dump();
  while (text.size() % 8 != 0) text.push_back(' ');

  WriteFileAtomically(path, [&](std::ostream& out) {
    uint8_t length[8];
    uint64_t n = text.size();
    for (int k = 0; k < 8; ++k, n >>= 8) length[k] = static_cast<uint8_t>(n & 0xff);
    out.write(reinterpret_cast<const char*>(length), 8);
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    for (const SafetensorsEntry& entry : entries) {
      if (entry.view.numel() == 0) continue;
      if (entry.view.IsContiguous()) {
        out.write(reinterpret_cast<const char*>(entry.view.data()),
                  static_cast<std::streamsize>(entry.view.nbytes()));
      } else {
        const std::vector<uint8_t> bytes = entry.view.ContiguousBytes();
        out.write(reinterpret_cast<const char*>(bytes.data()),
                  static_cast<std::streamsize>(bytes.size()));
      }
    }
  });
}

}  // namespace scal3r
