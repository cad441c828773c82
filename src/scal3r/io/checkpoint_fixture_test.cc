// Every file of the checkpoint fixture folder ($SCAL3R_CHECKPOINT_FIXTURE, by default
// ../shared/fixtures/checkpoints) is read and compared with its expected.json entry tensor by
// tensor (dtype, shape, strides, storage offset and size, sums, first elements, SHA-256 of the
// contiguous bytes) and value by value; every file under `corrupt` must be rejected with an error.
#include <cmath>
#include <fstream>
#include <map>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/io/checkpoint.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/sha256.h"
#include "scal3r/io/checkpoint_test_utils.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

std::filesystem::path FixtureDir() {
  return testing::DataDir("SCAL3R_CHECKPOINT_FIXTURE", "fixtures/checkpoints");
}

nlohmann::json Expected() {
  std::ifstream in(FixtureDir() / "expected.json");
  return nlohmann::json::parse(in);
}

using testing::JoinKeyPath;

void CheckTensor(const Checkpoint& checkpoint, const nlohmann::json& t) {
  const std::string key = JoinKeyPath(t.at("key_path"));
  SCOPED_TRACE("tensor " + key);
  const CheckpointTensor* tensor = checkpoint.FindTensor(key);
  ASSERT_NE(tensor, nullptr) << "missing tensor";
  const TensorView& v = tensor->view;
  EXPECT_EQ(DTypeName(v.dtype), t.at("dtype").get<std::string>());
  EXPECT_EQ(v.shape, t.at("shape").get<std::vector<int64_t>>());
  EXPECT_EQ(v.strides, t.at("stride").get<std::vector<int64_t>>());
  EXPECT_EQ(v.storage_offset, t.at("storage_offset").get<int64_t>());
  if (t.contains("storage_numel")) {
    EXPECT_EQ(v.storage_numel, t.at("storage_numel").get<int64_t>());
  }
  EXPECT_EQ(v.numel(), t.at("numel").get<int64_t>());
  if (t.contains("contiguous")) {
    EXPECT_EQ(v.IsContiguous(), t.at("contiguous").get<bool>());
  }
  const double sum = t.at("sum_float64").get<double>();
  if (t.value("sum_is_exact", false)) {
    EXPECT_EQ(v.SumFloat64(), sum);
  } else {
    EXPECT_NEAR(v.SumFloat64(), sum, 1e-12 * std::max(1.0, std::abs(sum)));
  }
  const auto& first4 = t.at("first4");
  ASSERT_LE(first4.size(), static_cast<size_t>(std::max<int64_t>(v.numel(), 0)));
  for (size_t k = 0; k < first4.size(); ++k) {
    const double expected = first4[k].is_boolean() ? (first4[k].get<bool>() ? 1.0 : 0.0)
                                                   : first4[k].get<double>();
    EXPECT_EQ(v.ElementAsDouble(static_cast<int64_t>(k)), expected) << "element " << k;
  }
  if (t.contains("sha256_contiguous_le")) {
    const std::vector<uint8_t> bytes = v.ContiguousBytes();
    EXPECT_EQ(Sha256Hex(bytes.data(), bytes.size()), t.at("sha256_contiguous_le").get<std::string>());
  }
}

TEST(CheckpointFixture, EveryFileMatchesExpected) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "expected.json");
  const nlohmann::json expected = Expected();
  ASSERT_FALSE(expected.at("files").empty());
  for (const auto& [name, f] : expected.at("files").items()) {
    SCOPED_TRACE("file " + name);
    const Checkpoint checkpoint = LoadCheckpoint(FixtureDir() / name);
    const std::string container = f.at("container").get<std::string>();
    const CheckpointFormat format = container == "torch_zip"      ? CheckpointFormat::kTorchZip
                                    : container == "torch_legacy" ? CheckpointFormat::kTorchLegacy
                                                                  : CheckpointFormat::kSafetensors;
    EXPECT_EQ(checkpoint.format, format);
    ASSERT_EQ(checkpoint.tensors.size(), f.at("tensors").size());
    for (const auto& t : f.at("tensors")) CheckTensor(checkpoint, t);
    if (f.contains("values")) {
      for (const auto& v : f.at("values")) {
        const std::string key = JoinKeyPath(v.at("key_path"));
        const nlohmann::ordered_json* value = checkpoint.FindValue(key);
        ASSERT_NE(value, nullptr) << "missing value " << key;
        EXPECT_EQ(nlohmann::json(*value), v.at("value")) << "value " << key;
      }
    }
    if (f.contains("metadata")) {
      std::map<std::string, std::string> metadata(checkpoint.metadata.begin(),
                                                   checkpoint.metadata.end());
      if (f.at("metadata").is_null()) {
        EXPECT_TRUE(metadata.empty());
      } else {
        EXPECT_EQ(nlohmann::json(metadata), f.at("metadata"));
      }
    }
    // Tensor views keep the mapped file alive on their own.
    for (const CheckpointTensor& t : checkpoint.tensors) EXPECT_NE(t.view.owner, nullptr);
  }
}

TEST(CheckpointFixture, ModelStringFromOmegaConfAndArgparse) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "expected.json");
  const nlohmann::json expected = Expected();
  for (const char* name : {"zip_nested.pth", "argparse_args.pth"}) {
    const Checkpoint checkpoint = LoadCheckpoint(FixtureDir() / name);
    std::string model;
    for (const auto& v : expected["files"][name]["values"]) {
      if (JoinKeyPath(v["key_path"]) == "args/model") model = v["value"].get<std::string>();
    }
    ASSERT_FALSE(model.empty()) << name;
    ASSERT_TRUE(checkpoint.ModelString().has_value()) << name;
    EXPECT_EQ(*checkpoint.ModelString(), model) << name;
  }
}

TEST(CheckpointFixture, CorruptFilesAreRejected) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "expected.json");
  const nlohmann::json expected = Expected();
  ASSERT_FALSE(expected.at("corrupt").empty());
  for (const auto& [name, c] : expected.at("corrupt").items()) {
    ASSERT_TRUE(c.at("must_reject").get<bool>());
    try {
      LoadCheckpoint(FixtureDir() / name);
      ADD_FAILURE() << name << " was accepted";
    } catch (const Error& e) {
      // The message names the file.
      EXPECT_NE(std::string(e.what()).find(std::filesystem::path(name).filename().string()),
                std::string::npos)
          << name << ": " << e.what();
    }
  }
}

}  // namespace
}  // namespace scal3r
