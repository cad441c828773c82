// A small binary archive for checkpoints of a run (pipeline/run_checkpoint.h): values are written
// in the machine's byte order, exactly (doubles bit for bit), and read back in the same order.
// Sections are marked with tags so that a reader out of step fails with the section's name instead
// of reading garbage; every read is bounds-checked and a short or foreign file throws
// scal3r::Error naming the file. Not a portable exchange format: a checkpoint is read by the same
// build on the same kind of machine.
#pragma once

#include <cstdint>
#include <cstring>
#include <map>
#include <ostream>
#include <set>
#include <string>
#include <type_traits>
#include <vector>

#include "scal3r/util/logging.h"

namespace scal3r {

class BinaryWriter {
 public:
  explicit BinaryWriter(std::ostream* out) : out_(out) {}

  void PutBytes(const void* data, size_t bytes) {
    out_->write(static_cast<const char*>(data), static_cast<std::streamsize>(bytes));
    written_ += bytes;
  }
  template <typename T>
  void Put(const T& value) {
    static_assert(std::is_arithmetic_v<T> || std::is_enum_v<T>, "Put takes numbers and enums");
    PutBytes(&value, sizeof(T));
  }
  template <typename T>
  void PutArray(const T* data, size_t n) {
    static_assert(std::is_arithmetic_v<T>, "PutArray takes numbers");
    PutBytes(data, n * sizeof(T));
  }
  void PutString(const std::string& s) {
    Put<uint64_t>(s.size());
    PutBytes(s.data(), s.size());
  }
  // A vector of numbers (or of trivially copyable structs of numbers).
  template <typename T>
  void PutVector(const std::vector<T>& v) {
    static_assert(std::is_trivially_copyable_v<T>, "PutVector takes trivially copyable values");
    Put<uint64_t>(v.size());
    PutBytes(v.data(), v.size() * sizeof(T));
  }
  void PutBoolVector(const std::vector<bool>& v) {
    Put<uint64_t>(v.size());
    for (const bool b : v) Put<uint8_t>(b ? 1 : 0);
  }
  template <typename T>
  void PutSet(const std::set<T>& s) {
    Put<uint64_t>(s.size());
    for (const T& x : s) Put(x);
  }
  // A section marker: the reader's Expect(tag) checks it.
  void Tag(const char* tag) { PutString(tag); }

  bool good() const { return out_->good(); }
  size_t bytes_written() const { return written_; }

 private:
  std::ostream* out_;
  size_t written_ = 0;
};

class BinaryReader {
 public:
  // `data` is the archive's bytes; `name` (the file) goes into every error.
  BinaryReader(std::string data, std::string name) : data_(std::move(data)), name_(std::move(name)) {}

  void GetBytes(void* out, size_t bytes) {
    SCAL3R_THROW_CHECK(bytes <= data_.size() - pos_)
        << name_ << ": truncated (" << bytes << " bytes wanted at offset " << pos_ << " of " << data_.size()
        << (section_.empty() ? "" : ", in section '" + section_ + "'") << ")";
    std::memcpy(out, data_.data() + pos_, bytes);
    pos_ += bytes;
  }
  template <typename T>
  T Get() {
    static_assert(std::is_arithmetic_v<T> || std::is_enum_v<T>, "Get takes numbers and enums");
    T value;
    GetBytes(&value, sizeof(T));
    return value;
  }
  template <typename T>
  void GetArray(T* data, size_t n) {
    static_assert(std::is_arithmetic_v<T>, "GetArray takes numbers");
    GetBytes(data, n * sizeof(T));
  }
  // A count that must fit in what is left of the file at `element_bytes` each.
  uint64_t GetCount(size_t element_bytes) {
    const uint64_t n = Get<uint64_t>();
    SCAL3R_THROW_CHECK(element_bytes == 0 || n <= (data_.size() - pos_) / element_bytes)
        << name_ << ": a count of " << n << " at offset " << pos_ - sizeof(uint64_t) << " exceeds the file"
        << (section_.empty() ? "" : " (section '" + section_ + "')");
    return n;
  }
  std::string GetString() {
    std::string s(GetCount(1), '\0');
    GetBytes(s.data(), s.size());
    return s;
  }
  template <typename T>
  std::vector<T> GetVector() {
    static_assert(std::is_trivially_copyable_v<T>, "GetVector takes trivially copyable values");
    std::vector<T> v(GetCount(sizeof(T)));
    GetBytes(v.data(), v.size() * sizeof(T));
    return v;
  }
  std::vector<bool> GetBoolVector() {
    std::vector<bool> v(GetCount(1));
    for (size_t i = 0; i < v.size(); ++i) v[i] = Get<uint8_t>() != 0;
    return v;
  }
  template <typename T>
  std::set<T> GetSet() {
    std::set<T> s;
    const uint64_t n = GetCount(sizeof(T));
    for (uint64_t i = 0; i < n; ++i) s.insert(Get<T>());
    return s;
  }
  // Checks a section marker written by BinaryWriter::Tag.
  void Expect(const char* tag) {
    const size_t at = pos_;
    std::string found;
    try {
      found = GetString();
    } catch (const Error&) {
      found = "(unreadable)";
    }
    SCAL3R_THROW_CHECK(found == tag) << name_ << ": section '" << tag << "' expected at offset " << at << ", found '"
                                     << found.substr(0, 40) << "' (not a checkpoint of this version?)";
    section_ = tag;
  }
  bool at_end() const { return pos_ == data_.size(); }
  size_t remaining() const { return data_.size() - pos_; }
  // A stored enum, checked to be one of 0 .. count - 1.
  template <typename E>
  E GetEnum(int count) {
    const E e = Get<E>();
    SCAL3R_THROW_CHECK(static_cast<int>(e) >= 0 && static_cast<int>(e) < count)
        << name_ << ": value " << static_cast<int>(e) << " out of range"
        << (section_.empty() ? "" : " (section '" + section_ + "')");
    return e;
  }
  const std::string& name() const { return name_; }

 private:
  std::string data_;
  std::string name_;
  size_t pos_ = 0;
  std::string section_;
};

}  // namespace scal3r
