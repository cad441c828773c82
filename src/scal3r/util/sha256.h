// SHA-256 (FIPS 180-4), for checksums of files and tensor bytes.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>

namespace scal3r {

class Sha256 {
 public:
  Sha256();
  void Update(const void* data, size_t size);
  // The digest as 64 lowercase hex characters. Ends the computation.
  std::string HexDigest();

 private:
  void Block(const uint8_t* block);

  std::array<uint32_t, 8> state_;
  std::array<uint8_t, 64> buffer_{};
  size_t buffer_size_ = 0;
  uint64_t total_bytes_ = 0;
};

// SHA-256 of `size` bytes as hex.
std::string Sha256Hex(const void* data, size_t size);

}  // namespace scal3r
