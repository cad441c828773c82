#include "scal3r/io/npy.h"

#include <fstream>

#include <gtest/gtest.h>

#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

// A .npy file as NumPy writes it: magic, version, header length, dict padded to 64, data.
void WriteRaw(const std::filesystem::path& path, const std::string& dict, const std::string& data) {
  std::string header = dict;
  while ((10 + header.size() + 1) % 64 != 0) header.push_back(' ');
  header.push_back('\n');
  std::string out = "\x93NUMPY";
  out += std::string("\x01\x00", 2);
  out.push_back(static_cast<char>(header.size()));
  out.push_back('\0');
  std::ofstream(path, std::ios::binary) << out << header << data;
}

TEST(Npy, RoundTripAndNumpyLayouts) {
  const auto dir = testing::MakeTempDir("npy");
  WriteNpy(dir / "a.npy", {2, 3}, {1, 2, 3, 4, 5, 6});
  const NpyArray a = ReadNpy(dir / "a.npy");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.values, (std::vector<float>{1, 2, 3, 4, 5, 6}));
  WriteNpy(dir / "v.npy", {4}, {1, 2, 3, 4});
  EXPECT_EQ(ReadNpy(dir / "v.npy").shape, (std::vector<int64_t>{4}));
  // Fortran order: memory holds columns first.
  const float f[6] = {1, 4, 2, 5, 3, 6};
  WriteRaw(dir / "f.npy", "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }",
           std::string(reinterpret_cast<const char*>(f), sizeof(f)));
  EXPECT_EQ(ReadNpy(dir / "f.npy").values, (std::vector<float>{1, 2, 3, 4, 5, 6}));
  // float16.
  const uint16_t h[2] = {0x3c00, 0xc000};
  WriteRaw(dir / "h.npy", "{'descr': '<f2', 'fortran_order': False, 'shape': (2,), }",
           std::string(reinterpret_cast<const char*>(h), sizeof(h)));
  EXPECT_EQ(ReadNpy(dir / "h.npy").values, (std::vector<float>{1.0f, -2.0f}));
  // Errors name the file.
  WriteRaw(dir / "short.npy", "{'descr': '<f4', 'fortran_order': False, 'shape': (5,), }", "abcd");
  EXPECT_THROW(ReadNpy(dir / "short.npy"), Error);
  WriteRaw(dir / "type.npy", "{'descr': '<c8', 'fortran_order': False, 'shape': (1,), }", std::string(8, '\0'));
  EXPECT_THROW(ReadNpy(dir / "type.npy"), Error);
  std::ofstream(dir / "junk.npy") << "hello";
  EXPECT_THROW(ReadNpy(dir / "junk.npy"), Error);
  // Shapes the fuzzer found: a dimension of 20 digits (std::stoll would throw its own
  // exception) and dimensions whose product overflows: named errors.
  WriteRaw(dir / "digits.npy", "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999,), }", "");
  EXPECT_THROW(ReadNpy(dir / "digits.npy"), Error);
  WriteRaw(dir / "huge.npy",
           "{'descr': '<f4', 'fortran_order': False, 'shape': (549755813887, 549755813887, 549755813887), }", "abcd");
  try {
    ReadNpy(dir / "huge.npy");
    FAIL() << "a shape larger than the file";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("larger than the file"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace scal3r
