#include "scal3r/nn/state_dict.h"

#include <set>
#include <unordered_map>

#include "scal3r/nn/torch_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace nn {
namespace {

std::string ShapeText(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t k = 0; k < shape.size(); ++k) s += (k ? ", " : "") + std::to_string(shape[k]);
  return s + "]";
}

void CopyInto(const torch::Tensor& param, const TensorView& view) {
  torch::NoGradGuard no_grad;
  if (view.IsContiguous() && view.numel() > 0 && param.device().is_cpu()) {
    // Straight from the mapped file: no intermediate copy.
    const torch::Tensor blob = torch::from_blob(const_cast<uint8_t*>(view.data()), view.shape,
                                                torch::TensorOptions().dtype(TorchDtype(view.dtype)));
    param.copy_(blob);
  } else {
    param.copy_(TensorFromView(view));
  }
}

}  // namespace

std::map<std::string, TensorView> StateDictOf(const Checkpoint& checkpoint) {
  std::string prefix;
  for (const char* candidate : {"model/", "state_dict/"}) {
    for (const CheckpointTensor& t : checkpoint.tensors) {
      if (StartsWith(t.key, candidate)) {
        prefix = candidate;
        break;
      }
    }
    if (!prefix.empty()) break;
  }
  std::map<std::string, TensorView> tensors;
  for (const CheckpointTensor& t : checkpoint.tensors) {
    if (!StartsWith(t.key, prefix)) continue;
    tensors[t.key.substr(prefix.size())] = t.view;
  }
  for (const std::string strip : {"module.", "net."}) {
    bool all = !tensors.empty();
    for (const auto& [key, view] : tensors) all = all && StartsWith(key, strip);
    if (!all) continue;
    std::map<std::string, TensorView> stripped;
    for (const auto& [key, view] : tensors) stripped[key.substr(strip.size())] = view;
    tensors.swap(stripped);
  }
  return tensors;
}

void LoadStateDictStrict(torch::nn::Module& module, const std::map<std::string, TensorView>& tensors,
                         const std::vector<std::string>& ignore,
                         const std::map<std::string, std::string>& fallback,
                         std::vector<std::string>* copied, const std::vector<std::string>& optional) {
  // Group the module's names by tensor (aliases share one).
  std::vector<std::pair<torch::Tensor, std::vector<std::string>>> params;
  std::unordered_map<const void*, size_t> index;
  for (const auto& item : module.named_parameters(/*recurse=*/true)) {
    const void* impl = item.value().unsafeGetTensorImpl();
    const auto it = index.find(impl);
    if (it == index.end()) {
      index[impl] = params.size();
      params.push_back({item.value(), {item.key()}});
    } else {
      params[it->second].second.push_back(item.key());
    }
  }
  std::set<std::string> used;
  for (const auto& [param, names] : params) {
    const TensorView* view = nullptr;
    std::string source;
    for (const std::string& name : names) {
      const auto it = tensors.find(name);
      if (it != tensors.end()) {
        view = &it->second;
        source = name;
        break;
      }
    }
    if (view == nullptr) {
      for (const std::string& name : names) {
        const auto fb = fallback.find(name);
        if (fb != fallback.end() && tensors.count(fb->second) > 0) {
          view = &tensors.at(fb->second);
          source = fb->second;
          if (copied != nullptr) copied->push_back(name);
          break;
        }
      }
    }
    if (view == nullptr) {
      bool may_miss = false;
      for (const std::string& prefix : optional) may_miss = may_miss || StartsWith(names.front(), prefix);
      if (may_miss) continue;
    }
    SCAL3R_THROW_CHECK(view != nullptr)
        << "checkpoint has no tensor for parameter " << names.front() << " (shape "
        << ShapeText(param.sizes().vec()) << ")";
    SCAL3R_THROW_CHECK(view->shape == param.sizes().vec())
        << "checkpoint tensor " << source << " has shape " << ShapeText(view->shape)
        << " but the model expects " << ShapeText(param.sizes().vec()) << " for " << names.front();
    CopyInto(param, *view);
    for (const std::string& name : names) used.insert(name);
    used.insert(source);
  }
  for (const auto& [key, view] : tensors) {
    if (used.count(key) > 0) continue;
    bool ignored = false;
    for (const std::string& prefix : ignore) ignored = ignored || StartsWith(key, prefix);
    // A fallback source is used even when its own parameter exists under that name.
    SCAL3R_THROW_CHECK(ignored) << "checkpoint tensor " << key << " (shape " << ShapeText(view.shape)
                                << ") does not belong to the model";
  }
}

std::map<std::string, std::vector<int64_t>> ShapesOf(const std::map<std::string, TensorView>& tensors) {
  std::map<std::string, std::vector<int64_t>> shapes;
  for (const auto& [key, view] : tensors) shapes[key] = view.shape;
  return shapes;
}

}  // namespace nn
}  // namespace scal3r
