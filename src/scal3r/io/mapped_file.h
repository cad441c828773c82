// A read-only memory mapping of a whole file. Tensor views into checkpoints point into it and keep
// it alive through shared ownership, so multi-GB files are never copied into RAM.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>

namespace scal3r {

class MappedFile {
 public:
  // Maps `path` read-only. Throws scal3r::Error naming the path when it cannot be opened or mapped.
  static std::shared_ptr<const MappedFile> Open(const std::filesystem::path& path);
  // Wraps bytes already in memory (tests, fuzzing); the bytes are copied.
  static std::shared_ptr<const MappedFile> FromBytes(const void* data, size_t size,
                                                     const std::string& name = "<memory>");

  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  const uint8_t* data() const { return data_; }
  size_t size() const { return size_; }
  // The path (or name) the bytes came from, for error messages.
  const std::string& name() const { return name_; }

 private:
  MappedFile() = default;

  const uint8_t* data_ = nullptr;
  size_t size_ = 0;
  bool mapped_ = false;
  std::unique_ptr<uint8_t[]> owned_;
  std::string name_;
};

}  // namespace scal3r
