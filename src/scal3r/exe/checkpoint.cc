// scal3r checkpoint inspect|convert: read PyTorch (.pth, .ckpt) and safetensors checkpoints
// natively, executing nothing, and convert them to safetensors.
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "scal3r/exe/command.h"
#include "scal3r/io/checkpoint.h"
#include "scal3r/io/model_metadata.h"
#include "scal3r/io/safetensors.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

std::string ShapeText(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t k = 0; k < shape.size(); ++k) s += (k ? ", " : "") + std::to_string(shape[k]);
  return s + "]";
}

// Values of a checkpoint plus, for safetensors, its metadata under "__metadata__/<key>".
nlohmann::ordered_json ValuesJson(const Checkpoint& checkpoint) {
  nlohmann::ordered_json values = nlohmann::ordered_json::object();
  for (const auto& [key, value] : checkpoint.values) values[key] = value;
  for (const auto& [key, value] : checkpoint.metadata) values["__metadata__/" + key] = value;
  return values;
}

int Inspect(const std::string& path, const std::string& json_path) {
  const Checkpoint checkpoint = LoadCheckpoint(path);
  nlohmann::ordered_json tensors = nlohmann::ordered_json::array();
  int64_t total_bytes = 0;
  std::printf("%s: %s, %zu tensors\n", path.c_str(), ToString(checkpoint.format).c_str(),
              checkpoint.tensors.size());
  if (const auto model = checkpoint.ModelString()) std::printf("model: %s\n", model->c_str());
  std::printf("\n%-60s %-9s %-20s %12s %s\n", "key", "dtype", "shape", "bytes", "sum");
  for (const CheckpointTensor& t : checkpoint.tensors) {
    const double sum = t.view.SumFloat64();
    total_bytes += t.view.nbytes();
    std::printf("%-60s %-9s %-20s %12lld %.9g\n", t.key.c_str(), DTypeName(t.view.dtype).c_str(),
                ShapeText(t.view.shape).c_str(), static_cast<long long>(t.view.nbytes()), sum);
    nlohmann::ordered_json entry;
    entry["key"] = t.key;
    entry["dtype"] = DTypeName(t.view.dtype);
    entry["shape"] = t.view.shape;
    entry["bytes"] = t.view.nbytes();
    entry["sum"] = sum;
    tensors.push_back(entry);
  }
  std::printf("total %lld bytes in tensors\n", static_cast<long long>(total_bytes));
  const nlohmann::ordered_json values = ValuesJson(checkpoint);
  if (!values.empty()) {
    std::printf("\nvalues:\n");
    for (const auto& [key, value] : values.items()) {
      std::printf("  %s = %s\n", key.c_str(),
                  value.dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::replace).c_str());
    }
  }
  if (!json_path.empty()) {
    nlohmann::ordered_json json;
    json["tensors"] = tensors;
    json["values"] = values;
    WriteFileAtomically(json_path,
                        json.dump(2, ' ', false, nlohmann::ordered_json::error_handler_t::replace) +
                            "\n");
    spdlog::info("wrote {}", json_path);
  }
  return kExitSuccess;
}

// A float32 / float64 view as a contiguous float16 one (other dtypes unchanged).
TensorView ToHalf(const TensorView& view) {
  if (view.dtype != DType::kFloat32 && view.dtype != DType::kFloat64) return view;
  auto bits = std::make_shared<std::vector<uint16_t>>(static_cast<size_t>(view.numel()));
  for (int64_t k = 0; k < view.numel(); ++k) {
    (*bits)[static_cast<size_t>(k)] = FloatToHalf(static_cast<float>(view.ElementAsDouble(k)));
  }
  TensorView half;
  half.dtype = DType::kFloat16;
  half.shape = view.shape;
  half.strides.assign(view.shape.size(), 1);
  for (int64_t d = view.dim() - 2; d >= 0; --d) half.strides[d] = half.strides[d + 1] * view.shape[d + 1];
  half.storage_data = reinterpret_cast<const uint8_t*>(bits->data());
  half.storage_numel = view.numel();
  half.owner = bits;
  return half;
}

int Convert(const std::string& in, const std::string& out, const std::string& prefix, const std::string& dtype,
            const std::vector<std::string>& set_metadata) {
  const Checkpoint checkpoint = LoadCheckpoint(in);
  std::vector<SafetensorsEntry> entries;
  const auto cast = [&](const TensorView& v) { return dtype == "float16" ? ToHalf(v) : v; };
  for (const CheckpointTensor& t : checkpoint.tensors) {
    if (!prefix.empty()) {
      if (t.key.compare(0, prefix.size(), prefix) != 0) continue;
      entries.push_back({t.key.substr(prefix.size()), cast(t.view)});
    } else {
      entries.push_back({t.key, cast(t.view)});
    }
  }
  SCAL3R_THROW_CHECK(!entries.empty())
      << in << ": no tensors" << (prefix.empty() ? "" : " under prefix '" + prefix + "'");
  // The source's safetensors metadata is kept (model string, input size, ...), the model string of a
  // PyTorch file added.
  std::vector<std::pair<std::string, std::string>> metadata;
  for (const auto& [key, value] : checkpoint.metadata) {
    if (key != "scal3r_source") metadata.emplace_back(key, value);
  }
  const auto has = [&](const std::string& key) {
    for (const auto& [k, v] : metadata) {
      if (k == key) return true;
    }
    return false;
  };
  if (!has("format")) metadata.emplace_back("format", "pt");
  if (const auto model = checkpoint.ModelString(); model && !has("model")) metadata.emplace_back("model", *model);
  metadata.emplace_back("scal3r_source", std::filesystem::path(in).filename().string());
  // --metadata KEY=VALUE: added, or replacing the source's value.
  for (const std::string& kv : set_metadata) {
    const size_t eq = kv.find('=');
    SCAL3R_THROW_CHECK(eq != std::string::npos && eq > 0) << "--metadata '" << kv << "' is not KEY=VALUE";
    const std::string key = kv.substr(0, eq), value = kv.substr(eq + 1);
    SCAL3R_THROW_CHECK(key != "__metadata__") << "--metadata: the key __metadata__ is reserved";
    bool replaced = false;
    for (auto& [k, v] : metadata) {
      if (k == key) v = value, replaced = true;
    }
    if (!replaced) metadata.emplace_back(key, value);
  }
  // What a scal3r_* key means is checked by its reader, before `out` is written.
  ParseModelMetadata(metadata, out);
  WriteSafetensors(out, entries, metadata);
  std::printf("wrote %s: %zu tensors%s%s\n", out.c_str(), entries.size(),
              checkpoint.ModelString() ? ", model string kept" : "", dtype == "float16" ? ", float16" : "");
  return kExitSuccess;
}

}  // namespace

int RunCheckpoint(int argc, char** argv) {
  CLI::App app("Read PyTorch (.pth, Lightning .ckpt) and safetensors checkpoints without "
               "executing anything; convert them to safetensors.",
               "scal3r checkpoint");
  app.require_subcommand(1);

  std::string inspect_file, inspect_json;
  CLI::App* inspect = app.add_subcommand("inspect", "List every tensor and scalar value");
  inspect->add_option("file", inspect_file, "Checkpoint file")->required();
  inspect->add_option("--json", inspect_json,
                      "Write {tensors: [{key, dtype, shape, bytes, sum}], values: {key: value}}");

  std::string convert_in, convert_out, prefix, dtype = "keep";
  CLI::App* convert = app.add_subcommand("convert", "Convert to safetensors (model string kept)");
  convert->add_option("in", convert_in, "Input checkpoint")->required();
  convert->add_option("out", convert_out, "Output .safetensors file")->required();
  convert->add_option("--prefix", prefix,
                      "Only tensors whose key starts with this prefix, with it removed "
                      "(e.g. model/)");
  convert->add_option("--dtype", dtype, "keep, or float16: float tensors stored as IEEE half (loaders cast them "
                      "back to the model's float32)")
      ->check(CLI::IsMember({"keep", "float16"}))->capture_default_str();

  std::vector<std::string> set_metadata;
  convert->add_option("--metadata", set_metadata, "KEY=VALUE, repeatable: set a safetensors metadata entry (e.g. "
                      "scal3r_min_confidence=0 for a model whose confidences are not calibrated like the reference's)");

  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    if (inspect->parsed()) return Inspect(inspect_file, inspect_json);
    return Convert(convert_in, convert_out, prefix, dtype, set_metadata);
  });
}

}  // namespace scal3r
