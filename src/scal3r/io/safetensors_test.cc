#include "scal3r/io/safetensors.h"

#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

class SafetensorsTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::MakeTempDir("safetensors"); }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  // A file made of a JSON header (padded to 8 bytes) and `data_bytes` bytes of data.
  std::filesystem::path Make(const std::string& name, std::string header, size_t data_bytes,
                             int64_t length_override = -1) {
    while (header.size() % 8 != 0) header.push_back(' ');
    uint64_t n = length_override >= 0 ? static_cast<uint64_t>(length_override) : header.size();
    std::string bytes;
    for (int k = 0; k < 8; ++k, n >>= 8) bytes.push_back(static_cast<char>(n & 0xff));
    bytes += header;
    bytes += std::string(data_bytes, '\0');
    const auto path = dir_ / name;
    std::ofstream(path, std::ios::binary) << bytes;
    return path;
  }

  void ExpectRejected(const std::filesystem::path& path, const std::string& needle) {
    try {
      ReadSafetensors(MappedFile::Open(path));
      ADD_FAILURE() << path << " accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  }

  std::filesystem::path dir_;
};

TEST_F(SafetensorsTest, RoundTripKeepsValuesAndMetadata) {
  std::vector<float> storage(12);
  for (int i = 0; i < 12; ++i) storage[static_cast<size_t>(i)] = 0.25f * static_cast<float>(i);
  TensorView matrix;
  matrix.shape = {3, 4};
  matrix.strides = {4, 1};
  matrix.storage_data = reinterpret_cast<const uint8_t*>(storage.data());
  matrix.storage_numel = 12;
  TensorView transposed = matrix;  // written contiguously
  transposed.shape = {4, 3};
  transposed.strides = {1, 4};
  std::vector<int64_t> ids = {1, -2, int64_t{1} << 40};
  TensorView id_view;
  id_view.dtype = DType::kInt64;
  id_view.shape = {3};
  id_view.strides = {1};
  id_view.storage_data = reinterpret_cast<const uint8_t*>(ids.data());
  id_view.storage_numel = 3;
  TensorView empty = matrix;
  empty.shape = {0, 4};

  const auto path = dir_ / "out.safetensors";
  WriteSafetensors(path, {{"m", matrix}, {"m.t", transposed}, {"ids", id_view}, {"empty", empty}},
                   {{"model", "X(a=1)"}});
  const Checkpoint read = ReadSafetensors(MappedFile::Open(path));
  ASSERT_EQ(read.tensors.size(), 4u);
  EXPECT_EQ(read.tensors[0].key, "m");
  EXPECT_EQ(read.ModelString().value_or(""), "X(a=1)");
  const TensorView& t = read.FindTensor("m.t")->view;
  EXPECT_EQ(t.shape, (std::vector<int64_t>{4, 3}));
  EXPECT_TRUE(t.IsContiguous());
  for (int64_t k = 0; k < 12; ++k) EXPECT_EQ(t.ElementAsDouble(k), transposed.ElementAsDouble(k));
  EXPECT_EQ(read.FindTensor("ids")->view.ElementAsDouble(2), static_cast<double>(int64_t{1} << 40));
  EXPECT_EQ(read.FindTensor("empty")->view.numel(), 0);
  // The header is padded to a multiple of 8 bytes.
  const std::string bytes = ReadFileToString(path);
  uint64_t n = 0;
  std::memcpy(&n, bytes.data(), 8);
  EXPECT_EQ(n % 8, 0u);
}

TEST_F(SafetensorsTest, WriterRejectsDuplicateNamesAndKeepsOldFile) {
  const auto path = dir_ / "keep.safetensors";
  std::ofstream(path) << "old";
  std::vector<float> data(2);
  TensorView v;
  v.shape = {2};
  v.strides = {1};
  v.storage_data = reinterpret_cast<const uint8_t*>(data.data());
  v.storage_numel = 2;
  EXPECT_THROW(WriteSafetensors(path, {{"a", v}, {"a", v}}, {}), Error);
  EXPECT_THROW(WriteSafetensors(path, {{"__metadata__", v}}, {}), Error);
  EXPECT_EQ(ReadFileToString(path), "old");
}

TEST_F(SafetensorsTest, HeaderValidation) {
  const std::string ok = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})";
  EXPECT_NO_THROW(ReadSafetensors(MappedFile::Open(Make("ok", ok, 8))));
  ExpectRejected(Make("long", ok, 8, 1000), "exceeds file size");
  ExpectRejected(Make("huge", ok, 8, int64_t{1} << 40), "exceeds the limit");
  ExpectRejected(Make("json", R"({"a":{"dtype":"F32",)", 8), "not valid JSON");
  ExpectRejected(Make("array", R"([1,2])", 0), "does not start with '{'");
  ExpectRejected(Make("dtype", R"({"a":{"dtype":"F8","shape":[2],"data_offsets":[0,2]}})", 2),
                 "unsupported dtype 'F8'");
  ExpectRejected(Make("shape", R"({"a":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}})", 8),
                 "shape entry");
  ExpectRejected(Make("reversed", R"({"a":{"dtype":"F32","shape":[0],"data_offsets":[8,0]}})", 8),
                 "out of range");
  ExpectRejected(Make("past", R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})", 8),
                 "out of range");
  ExpectRejected(Make("size", R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", 8),
                 "size mismatch");
  ExpectRejected(Make("overlap",
                      R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                      R"("b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})",
                      12),
                 "overlaps");
  ExpectRejected(Make("hole",
                      R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},)"
                      R"("b":{"dtype":"F32","shape":[1],"data_offsets":[8,12]}})",
                      12),
                 "hole");
  ExpectRejected(Make("tail", ok, 12), "no tensor covers");
  ExpectRejected(Make("meta", R"({"__metadata__":{"k":1}})", 0), "is not a string");
  ExpectRejected(Make("overflow",
                      R"({"a":{"dtype":"F64","shape":[4611686018427387904,8],"data_offsets":[0,8]}})",
                      8),
                 "overflow");
}

}  // namespace
}  // namespace scal3r
