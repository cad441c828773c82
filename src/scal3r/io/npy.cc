#include "scal3r/io/npy.h"

#include "scal3r/io/mapped_file.h"
#include "scal3r/io/zip_archive.h"

#include <array>
#include <cctype>
#include <cstdint>
#include <cstring>
#include <string>

#include "scal3r/io/tensor_view.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

// The value of `key` in the header dict text ("{'descr': '<f4', 'fortran_order': False, ...}").
std::string HeaderField(const std::string& header, const std::string& key, const std::string& what) {
  const size_t at = header.find("'" + key + "'");
  SCAL3R_THROW_CHECK(at != std::string::npos) << what << ": .npy header has no '" << key << "'";
  size_t begin = header.find(':', at);
  SCAL3R_THROW_CHECK(begin != std::string::npos) << what << ": malformed .npy header";
  ++begin;
  while (begin < header.size() && header[begin] == ' ') ++begin;
  size_t end = begin;
  if (header[begin] == '(') {
    end = header.find(')', begin);
    SCAL3R_THROW_CHECK(end != std::string::npos) << what << ": malformed .npy shape";
    return header.substr(begin + 1, end - begin - 1);
  }
  if (header[begin] == '\'') {
    end = header.find('\'', begin + 1);
    SCAL3R_THROW_CHECK(end != std::string::npos) << what << ": malformed .npy header";
    return header.substr(begin + 1, end - begin - 1);
  }
  while (end < header.size() && header[end] != ',' && header[end] != '}') ++end;
  return header.substr(begin, end - begin);
}

}  // namespace

NpyArray ReadNpy(const std::filesystem::path& path) { return ParseNpy(ReadFileToString(path), path.string()); }

std::map<std::string, NpyArray> ReadNpz(const std::filesystem::path& path) {
  const std::string what = path.string();
  auto file = MappedFile::Open(path);
  SCAL3R_THROW_CHECK(ZipArchive::LooksLikeZip(file->data(), file->size())) << what << ": not a .npz (zip) file";
  const ZipArchive zip(file);
  std::map<std::string, NpyArray> arrays;
  for (const ZipRecord& r : zip.records()) {
    SCAL3R_THROW_CHECK(r.compression == 0) << what << ": " << r.name << " is compressed (np.savez_compressed is not supported)";
    std::string name = r.name;
    if (name.size() > 4 && name.compare(name.size() - 4, 4, ".npy") == 0) name.resize(name.size() - 4);
    arrays[name] = ParseNpy(std::string(reinterpret_cast<const char*>(zip.Data(r)), r.size), what + ":" + r.name);
  }
  return arrays;
}

NpyArray ParseNpy(const std::string& bytes, const std::string& what) {
  SCAL3R_THROW_CHECK(bytes.size() >= 10 && bytes.compare(0, 6, "\x93NUMPY") == 0) << what << ": not a .npy file";
  const int major = static_cast<uint8_t>(bytes[6]);
  size_t header_len, offset;
  if (major == 1) {
    header_len = static_cast<uint8_t>(bytes[8]) | (static_cast<size_t>(static_cast<uint8_t>(bytes[9])) << 8);
    offset = 10;
  } else {
    SCAL3R_THROW_CHECK((major == 2 || major == 3) && bytes.size() >= 12) << what << ": unsupported .npy version " << major;
    header_len = 0;
    for (int k = 3; k >= 0; --k) header_len = (header_len << 8) | static_cast<uint8_t>(bytes[8 + k]);
    offset = 12;
  }
  SCAL3R_THROW_CHECK(offset + header_len <= bytes.size()) << what << ": .npy header runs past the file";
  const std::string header = bytes.substr(offset, header_len);
  const std::string descr = HeaderField(header, "descr", what);
  const bool fortran = HeaderField(header, "fortran_order", what).find("True") != std::string::npos;
  NpyArray array;
  int64_t count = 1;
  const std::string shape = HeaderField(header, "shape", what);
  size_t pos = 0;
  while (pos < shape.size()) {
    while (pos < shape.size() && (shape[pos] == ' ' || shape[pos] == ',')) ++pos;
    if (pos >= shape.size()) break;
    size_t end = pos;
    while (end < shape.size() && std::isdigit(static_cast<unsigned char>(shape[end]))) ++end;
    SCAL3R_THROW_CHECK(end > pos && end - pos <= 13) << what << ": malformed .npy shape (" << shape << ")";
    array.shape.push_back(std::stoll(shape.substr(pos, end - pos)));
    SCAL3R_THROW_CHECK(array.shape.back() >= 0 && array.shape.back() < (int64_t{1} << 40)) << what << ": bad .npy shape";
    // More elements than the file has bytes cannot fit (and would overflow the count).
    SCAL3R_THROW_CHECK(count == 0 || array.shape.back() <= static_cast<int64_t>(bytes.size()) / count)
        << what << ": .npy shape (" << shape << ") larger than the file";
    count *= array.shape.back();
    pos = end;
  }
  size_t element = 0;
  if (descr == "<f4") element = 4;
  else if (descr == "<f2") element = 2;
  else if (descr == "<f8") element = 8;
  else if (descr == "|u1" || descr == "<u1") element = 1;
  SCAL3R_THROW_CHECK(element > 0) << what << ": unsupported .npy dtype '" << descr << "'";
  const size_t data = offset + header_len;
  SCAL3R_THROW_CHECK(bytes.size() - data >= static_cast<size_t>(count) * element)
      << what << ": .npy data shorter than its shape needs";
  std::vector<float> values(static_cast<size_t>(count));
  const uint8_t* p = reinterpret_cast<const uint8_t*>(bytes.data() + data);
  for (int64_t i = 0; i < count; ++i) {
    const uint8_t* e = p + static_cast<size_t>(i) * element;
    if (element == 4) {
      std::memcpy(&values[static_cast<size_t>(i)], e, 4);
    } else if (element == 2) {
      uint16_t h;
      std::memcpy(&h, e, 2);
      values[static_cast<size_t>(i)] = static_cast<float>(HalfToDouble(h));
    } else if (element == 8) {
      double d;
      std::memcpy(&d, e, 8);
      values[static_cast<size_t>(i)] = static_cast<float>(d);
    } else {
      values[static_cast<size_t>(i)] = static_cast<float>(*e);
    }
  }
  if (fortran && array.shape.size() > 1) {
    // Column-major -> row-major.
    std::vector<float> c(values.size());
    const size_t dims = array.shape.size();
    std::vector<int64_t> index(dims, 0);
    for (int64_t i = 0; i < count; ++i) {
      int64_t f = 0, stride = 1;
      for (size_t d = 0; d < dims; ++d) {
        f += index[d] * stride;
        stride *= array.shape[d];
      }
      c[static_cast<size_t>(i)] = values[static_cast<size_t>(f)];
      for (size_t d = dims; d-- > 0;) {
        if (++index[d] < array.shape[d]) break;
        index[d] = 0;
      }
    }
    values.swap(c);
  }
  array.values = std::move(values);
  return array;
}

namespace {

std::string NpyHeader(const std::vector<int64_t>& shape, const char* descr, int64_t* count) {
  *count = 1;
  std::string dims;
  for (size_t k = 0; k < shape.size(); ++k) {
    *count *= shape[k];
    dims += (k > 0 ? ", " : "") + std::to_string(shape[k]);
  }
  if (shape.size() == 1) dims += ",";  // Python's one-tuple
  std::string header = std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': (" + dims + "), }";
  while ((10 + header.size() + 1) % 64 != 0) header.push_back(' ');
  header.push_back('\n');
  std::string out = "\x93NUMPY";
  out.push_back('\x01');
  out.push_back('\x00');
  out.push_back(static_cast<char>(header.size() & 0xff));
  out.push_back(static_cast<char>(header.size() >> 8));
  return out + header;
}

uint32_t Crc32(const std::string& bytes) {
  static const auto table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t n = 0; n < 256; ++n) {
      uint32_t c = n;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[n] = c;
    }
    return t;
  }();
  uint32_t c = 0xFFFFFFFFu;
  for (const char b : bytes) c = table[(c ^ static_cast<uint8_t>(b)) & 0xff] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

void AppendLe(std::string* out, uint64_t value, int bytes) {
  for (int k = 0; k < bytes; ++k) out->push_back(static_cast<char>((value >> (8 * k)) & 0xff));
}

}  // namespace

void WriteNpy(const std::filesystem::path& path, const std::vector<int64_t>& shape, const std::vector<float>& values) {
  int64_t count = 0;
  std::string out = NpyHeader(shape, "<f4", &count);
  SCAL3R_THROW_CHECK(count == static_cast<int64_t>(values.size()))
      << path.string() << ": shape holds " << count << " values, got " << values.size();
  out.append(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(float));
  WriteFileAtomically(path, out);
}

std::string FormatNpy(const std::vector<int64_t>& shape, const std::vector<double>& values, bool float64) {
  int64_t count = 0;
  std::string out = NpyHeader(shape, float64 ? "<f8" : "<f4", &count);
  SCAL3R_THROW_CHECK(count == static_cast<int64_t>(values.size()))
      << ".npy: shape holds " << count << " values, got " << values.size();
  for (const double v : values) {
    if (float64) {
      out.append(reinterpret_cast<const char*>(&v), sizeof(double));
    } else {
      const float f = static_cast<float>(v);
      out.append(reinterpret_cast<const char*>(&f), sizeof(float));
    }
  }
  return out;
}

void WriteNpz(const std::filesystem::path& path, const std::map<std::string, std::string>& arrays) {
  // Stored members, no data descriptors, no ZIP64 (a benchmark's camera files are small).
  std::string out, directory;
  for (const auto& [name, bytes] : arrays) {
    const std::string member = name + ".npy";
    SCAL3R_THROW_CHECK(bytes.size() < 0xFFFFFFFFu && out.size() < 0xFFFFFFFFu)
        << path.string() << ": " << member << " is too large for a zip without ZIP64";
    const uint32_t crc = Crc32(bytes);
    const uint64_t offset = out.size();
    // The fields the local header and the central directory entry share, from "version needed"
    // to the extra field's length.
    std::string fields;
    AppendLe(&fields, 20, 2);    // version needed
    AppendLe(&fields, 0, 2);     // flags
    AppendLe(&fields, 0, 2);     // stored
    AppendLe(&fields, 0, 2);     // time
    AppendLe(&fields, 0x21, 2);  // date (1980-01-01)
    AppendLe(&fields, crc, 4);
    AppendLe(&fields, bytes.size(), 4);  // compressed
    AppendLe(&fields, bytes.size(), 4);  // uncompressed
    AppendLe(&fields, member.size(), 2);
    AppendLe(&fields, 0, 2);  // extra
    AppendLe(&out, 0x04034b50, 4);  // local file header
    out += fields;
    out += member;
    out += bytes;
    AppendLe(&directory, 0x02014b50, 4);  // central directory entry
    AppendLe(&directory, 20, 2);          // version made by
    directory += fields;
    AppendLe(&directory, 0, 2);  // comment
    AppendLe(&directory, 0, 2);  // disk
    AppendLe(&directory, 0, 2);  // internal attributes
    AppendLe(&directory, 0, 4);  // external attributes
    AppendLe(&directory, offset, 4);
    directory += member;
  }
  const uint64_t directory_offset = out.size();
  out += directory;
  AppendLe(&out, 0x06054b50, 4);  // end of central directory
  AppendLe(&out, 0, 2);
  AppendLe(&out, 0, 2);
  AppendLe(&out, arrays.size(), 2);
  AppendLe(&out, arrays.size(), 2);
  AppendLe(&out, directory.size(), 4);
  AppendLe(&out, directory_offset, 4);
  AppendLe(&out, 0, 2);
  WriteFileAtomically(path, out);
}

}  // namespace scal3r
