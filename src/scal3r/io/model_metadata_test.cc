#include "scal3r/io/model_metadata.h"

#include <gtest/gtest.h>

#include "scal3r/io/safetensors.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

std::filesystem::path WriteModel(const std::filesystem::path& dir, const std::string& name,
                                 const std::vector<std::pair<std::string, std::string>>& metadata) {
  TensorView v;
  v.dtype = DType::kFloat32;
  v.shape = {1};
  v.strides = {1};
  auto data = std::make_shared<std::vector<uint8_t>>(4, 0);
  v.storage_data = data->data();
  v.storage_numel = 1;
  v.owner = data;
  const auto path = dir / name;
  WriteSafetensors(path, {{"w", v}}, metadata);
  return path;
}

TEST(ModelMetadata, ReadsTheSettingsOfTrainedModelsAndNothingFromOthers) {
  const auto dir = testing::MakeTempDir("model_metadata");
  const ModelMetadata m = ReadModelMetadata(WriteModel(
      dir, "a.safetensors", {{"scal3r_input", "128x96"}, {"scal3r_loop_input", "112"}, {"scal3r_loop_threshold", "0.62"},
                       {"scal3r_min_confidence", "0"}}));
  EXPECT_EQ(m.input_width, 128);
  EXPECT_EQ(m.input_height, 96);
  EXPECT_EQ(m.loop_input, 112);
  ASSERT_TRUE(m.loop_threshold.has_value());
  EXPECT_DOUBLE_EQ(*m.loop_threshold, 0.62);
  ASSERT_TRUE(m.min_confidence.has_value());
  EXPECT_DOUBLE_EQ(*m.min_confidence, 0.0);
  const ModelMetadata none = ReadModelMetadata(WriteModel(dir, "b.safetensors", {{"model", "x"}}));
  EXPECT_EQ(none.input_width, 0);
  EXPECT_EQ(none.loop_input, 0);
  EXPECT_FALSE(none.loop_threshold.has_value());
  EXPECT_FALSE(none.min_confidence.has_value());
}

TEST(ModelMetadata, NamesTheFileAndKeyOfABadValue) {
  const auto dir = testing::MakeTempDir("model_metadata_bad");
  for (const auto& [key, value] : std::vector<std::pair<std::string, std::string>>{
           {"scal3r_input", "128by96"}, {"scal3r_loop_input", "-3"}, {"scal3r_loop_input", "12a"},
           {"scal3r_loop_threshold", "1.5"}, {"scal3r_loop_threshold", ""}, {"scal3r_min_confidence", "-1"}}) {
    const auto path = WriteModel(dir, "bad.safetensors", {{key, value}});
    try {
      ReadModelMetadata(path);
      FAIL() << key << "=" << value << " accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("bad.safetensors"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace scal3r
