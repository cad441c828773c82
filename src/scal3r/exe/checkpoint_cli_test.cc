// `scal3r checkpoint inspect|convert` on every file of the checkpoint fixture folder
// ($SCAL3R_CHECKPOINT_FIXTURE, default ../shared/fixtures/checkpoints), as a user runs them.
#include <cmath>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/util/file_util.h"
#include "scal3r/io/checkpoint_test_utils.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

std::filesystem::path FixtureDir() {
  return testing::DataDir("SCAL3R_CHECKPOINT_FIXTURE", "fixtures/checkpoints");
}

using testing::JoinKeyPath;

size_t ElementSize(const std::string& dtype) {
  if (dtype == "float64" || dtype == "int64") return 8;
  if (dtype == "float32" || dtype == "int32") return 4;
  if (dtype == "float16" || dtype == "bfloat16") return 2;
  return 1;
}

class CheckpointCliTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::MakeTempDir("checkpoint_cli"); }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  testing::CliResult Run(const std::vector<std::string>& args) {
    return testing::RunScal3r(args, dir_);
  }
  nlohmann::json Inspect(const std::filesystem::path& file) {
    const auto json = dir_ / "inspect.json";
    const testing::CliResult r = Run({"checkpoint", "inspect", file.string(), "--json", json.string()});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return nlohmann::json::parse(ReadFileToString(json));
  }
  std::filesystem::path dir_;
};

TEST_F(CheckpointCliTest, InspectListsEveryTensorAndValue) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "expected.json");
  std::ifstream in(FixtureDir() / "expected.json");
  const nlohmann::json expected = nlohmann::json::parse(in);
  for (const auto& [name, f] : expected.at("files").items()) {
    SCOPED_TRACE(name);
    const nlohmann::json got = Inspect(FixtureDir() / name);
    const auto& tensors = got.at("tensors");
    ASSERT_EQ(tensors.size(), f.at("tensors").size());
    for (const auto& t : f.at("tensors")) {
      const std::string key = JoinKeyPath(t.at("key_path"));
      const auto it = std::find_if(tensors.begin(), tensors.end(),
                                   [&](const nlohmann::json& e) { return e.at("key") == key; });
      ASSERT_NE(it, tensors.end()) << key;
      EXPECT_EQ(it->at("dtype"), t.at("dtype")) << key;
      EXPECT_EQ(it->at("shape"), t.at("shape")) << key;
      EXPECT_EQ(it->at("bytes").get<int64_t>(),
                t.at("numel").get<int64_t>() *
                    static_cast<int64_t>(ElementSize(t.at("dtype").get<std::string>())))
          << key;
      const double sum = t.at("sum_float64").get<double>();
      EXPECT_NEAR(it->at("sum").get<double>(), sum, 1e-12 * std::max(1.0, std::abs(sum))) << key;
    }
    for (const auto& v : f.value("values", nlohmann::json::array())) {
      const std::string key = JoinKeyPath(v.at("key_path"));
      ASSERT_TRUE(got.at("values").contains(key)) << key;
      EXPECT_EQ(got["values"][key], v.at("value")) << key;
    }
  }
}

TEST_F(CheckpointCliTest, CorruptFilesExitTwoNamingTheFile) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "expected.json");
  std::ifstream in(FixtureDir() / "expected.json");
  const nlohmann::json expected = nlohmann::json::parse(in);
  for (const auto& [name, c] : expected.at("corrupt").items()) {
    const testing::CliResult r = Run({"checkpoint", "inspect", (FixtureDir() / name).string()});
    EXPECT_EQ(r.exit_code, 2) << name << ": " << r.err;
    EXPECT_NE(r.err.find(std::filesystem::path(name).filename().string()), std::string::npos)
        << r.err;
  }
  EXPECT_EQ(Run({"checkpoint", "inspect", (dir_ / "missing.pth").string()}).exit_code, 2);
  EXPECT_EQ(Run({"checkpoint"}).exit_code, 2);
}

TEST_F(CheckpointCliTest, ConvertKeepsTensorsAndModelString) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "expected.json");
  for (const char* name : {"zip_nested.pth", "argparse_args.pth", "legacy_format.pth",
                           "zip_views.pth", "lightning_like.ckpt"}) {
    SCOPED_TRACE(name);
    const auto source = FixtureDir() / name;
    const nlohmann::json before = Inspect(source);
    const auto out = dir_ / "out.safetensors";
    const testing::CliResult r = Run({"checkpoint", "convert", source.string(), out.string()});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const nlohmann::json after = Inspect(out);
    ASSERT_EQ(after.at("tensors").size(), before.at("tensors").size());
    for (size_t k = 0; k < before["tensors"].size(); ++k) {
      EXPECT_EQ(after["tensors"][k]["key"], before["tensors"][k]["key"]);
      EXPECT_EQ(after["tensors"][k]["shape"], before["tensors"][k]["shape"]);
      EXPECT_EQ(after["tensors"][k]["dtype"], before["tensors"][k]["dtype"]);
      EXPECT_EQ(after["tensors"][k]["sum"], before["tensors"][k]["sum"]);
    }
    if (before.at("values").contains("args/model")) {
      EXPECT_EQ(after["values"]["__metadata__/model"], before["values"]["args/model"]);
    }
  }
  // --prefix strips the state-dict prefix.
  const auto out = dir_ / "model.safetensors";
  ASSERT_EQ(Run({"checkpoint", "convert", (FixtureDir() / "zip_prefixed.pth").string(),
                 out.string(), "--prefix", "model/module."})
                .exit_code,
            0);
  const nlohmann::json stripped = Inspect(out);
  EXPECT_EQ(stripped["tensors"][0]["key"], "backbone.weight");
}

TEST_F(CheckpointCliTest, FailedConvertKeepsExistingOutput) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "expected.json");
  const auto out = dir_ / "keep.safetensors";
  std::ofstream(out) << "previous";
  const testing::CliResult r = Run({"checkpoint", "convert",
                                    (FixtureDir() / "corrupt/short_storage.pth").string(),
                                    out.string()});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(ReadFileToString(out), "previous");
}

TEST_F(CheckpointCliTest, ConvertSetsMetadataAndRejectsABadValueBeforeWriting) {
  SCAL3R_SKIP_IF_MISSING(FixtureDir() / "expected.json");
  const auto source = FixtureDir() / "zip_nested.pth";
  const auto out = dir_ / "meta.safetensors";
  testing::CliResult r = Run({"checkpoint", "convert", source.string(), out.string(), "--metadata",
                              "scal3r_min_confidence=0", "--metadata", "note=a=b"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json values = Inspect(out).at("values");
  EXPECT_EQ(values.at("__metadata__/scal3r_min_confidence"), "0");
  EXPECT_EQ(values.at("__metadata__/note"), "a=b");
  // A value its reader rejects, or no '=': exit 2 naming it, the existing output kept, nothing staged.
  std::ofstream(dir_ / "keep.safetensors") << "previous";
  for (const char* bad : {"scal3r_min_confidence=-2", "no_equals_sign"}) {
    r = Run({"checkpoint", "convert", source.string(), (dir_ / "keep.safetensors").string(), "--metadata", bad});
    EXPECT_EQ(r.exit_code, 2) << bad;
    EXPECT_NE(r.err.find(std::string(bad).substr(0, 10)), std::string::npos) << r.err;
    EXPECT_EQ(ReadFileToString(dir_ / "keep.safetensors"), "previous");
    EXPECT_FALSE(std::filesystem::exists(dir_ / "keep.safetensors.partial"));
  }
}

}  // namespace
}  // namespace scal3r
