#include "scal3r/io/checkpoint.h"

#include <cstring>
#include <unordered_map>
#include <unordered_set>

#include "scal3r/io/pickle.h"
#include "scal3r/io/safetensors.h"
#include "scal3r/io/zip_archive.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

// The legacy (pre-1.6) torch.save magic number 0x1950a86a20f9469cfc6c as LONG1 bytes.
constexpr uint8_t kLegacyMagic[] = {0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19};
constexpr int64_t kLegacyProtocolVersion = 1001;

// Storages by key; the loader fills their bytes (zip: at once, legacy: after the data pickle).
class StorageTable {
 public:
  explicit StorageTable(std::string what) : what_(std::move(what)) {}

  // Persistent id ('storage', StorageClass, key, location, numel[, view_metadata]) -> node.
  PickleNode* Resolve(PickleDocument* doc, PickleNode* pid) {
    SCAL3R_THROW_CHECK(pid->kind == PickleKind::kTuple && pid->items.size() >= 5 &&
                       pid->items[0]->kind == PickleKind::kString &&
                       pid->items[0]->text == "storage")
        << what_ << ": unsupported persistent id (expected ('storage', type, key, location, "
                    "numel))";
    const PickleNode* type = pid->items[1];
    DType dtype;
    SCAL3R_THROW_CHECK(type->kind == PickleKind::kGlobal && type->module == "torch" &&
                       DTypeFromStorageClass(type->name, &dtype))
        << what_ << ": unsupported storage type "
        << (type->kind == PickleKind::kGlobal ? type->QualifiedName() : std::string("?"));
    const PickleNode* key = pid->items[2];
    SCAL3R_THROW_CHECK(key->kind == PickleKind::kString) << what_ << ": storage key is not a string";
    const PickleNode* numel = pid->items[4];
    SCAL3R_THROW_CHECK(numel->kind == PickleKind::kInt && numel->int_value >= 0)
        << what_ << ": storage " << key->text << " has an invalid element count";
    PickleNode*& node = storages_[key->text];
    if (node == nullptr) {
      node = doc->New(PickleKind::kStorage);
      node->dtype = dtype;
      node->storage_key = key->text;
      node->storage_numel = numel->int_value;
      order_.push_back(node);
    }
    SCAL3R_THROW_CHECK(node->dtype == dtype)
        << what_ << ": storage " << key->text << " is used with two dtypes";
    if (pid->items.size() >= 6 && pid->items[5]->kind != PickleKind::kNone) {
      SCAL3R_THROW() << what_ << ": storage views (legacy view_metadata) are not supported";
    }
    return node;
  }

  const std::vector<PickleNode*>& storages() const { return order_; }
  PickleNode* Find(const std::string& key) const {
    const auto it = storages_.find(key);
    return it == storages_.end() ? nullptr : it->second;
  }

 private:
  std::string what_;
  std::unordered_map<std::string, PickleNode*> storages_;
  std::vector<PickleNode*> order_;
};

void BindStorage(PickleNode* storage, const uint8_t* data, uint64_t nbytes, const std::string& what) {
  const uint64_t needed =
      static_cast<uint64_t>(storage->storage_numel) * DTypeSize(storage->dtype);
  SCAL3R_THROW_CHECK(nbytes == needed)
      << what << ": storage " << storage->storage_key << " has " << nbytes << " bytes but "
      << storage->storage_numel << " x " << DTypeName(storage->dtype) << " needs " << needed;
  storage->storage_data = data;
  storage->storage_bound = true;
}

std::string KeyText(const PickleNode* key) {
  switch (key->kind) {
    case PickleKind::kString:
      return key->text;
    case PickleKind::kInt:
      return std::to_string(key->int_value);
    case PickleKind::kBool:
      return key->bool_value ? "True" : "False";
    case PickleKind::kNone:
      return "None";
    case PickleKind::kFloat:
      return nlohmann::json(key->float_value).dump();
    case PickleKind::kGlobal:
      return key->QualifiedName();
    default:
      return "?";
  }
}

std::string BigIntText(const std::string& bytes) {
  // Little-endian two's complement -> "0x..." (magnitude of a negative number prefixed with '-').
  std::vector<uint8_t> b(bytes.begin(), bytes.end());
  const bool negative = !b.empty() && (b.back() & 0x80);
  if (negative) {
    int carry = 1;
    for (uint8_t& x : b) {
      const int v = static_cast<uint8_t>(~x) + carry;
      x = static_cast<uint8_t>(v & 0xff);
      carry = v >> 8;
    }
  }
  static const char* kHex = "0123456789abcdef";
  std::string out = negative ? "-0x" : "0x";
  bool leading = true;
  for (size_t k = b.size(); k-- > 0;) {
    for (int shift : {4, 0}) {
      const int digit = (b[k] >> shift) & 0xf;
      if (leading && digit == 0) continue;
      leading = false;
      out.push_back(kHex[digit]);
    }
  }
  if (leading) out.push_back('0');
  return out;
}

// Strings from a hostile file may not be UTF-8: invalid bytes become U+FFFD.
nlohmann::ordered_json PrintableString(const std::string& text) {
  const std::string dumped = nlohmann::ordered_json(text).dump(
      -1, ' ', false, nlohmann::ordered_json::error_handler_t::replace);
  return nlohmann::ordered_json::parse(dumped);
}

bool IsOmegaConfContainer(const PickleNode* n) {
  return n->kind == PickleKind::kObject &&
         ((n->module == "omegaconf.dictconfig" && n->name == "DictConfig") ||
          (n->module == "omegaconf.listconfig" && n->name == "ListConfig"));
}

bool IsOmegaConfValueNode(const PickleNode* n) {
  return n->kind == PickleKind::kObject && n->module == "omegaconf.nodes";
}

// Walks the object graph, turning it into keyed tensors and values.
class Flattener {
 public:
  Flattener(const std::string& what, const std::shared_ptr<const MappedFile>& file,
            const CheckpointOptions& options, Checkpoint* out)
      : what_(what), file_(file), options_(options), out_(out) {}

  void Visit(const PickleNode* node, const std::string& key, int depth) {
    SCAL3R_THROW_CHECK(depth <= options_.max_depth)
        << what_ << ": containers nested deeper than " << options_.max_depth << " at '" << key << "'";
    if (on_path_.count(node) > 0) return;  // a back reference (e.g. OmegaConf _parent)
    on_path_.insert(node);
    VisitNode(node, key, depth);
    on_path_.erase(node);
  }

 private:
  static std::string Join(const std::string& key, const std::string& part) {
    return key.empty() ? part : key + "/" + part;
  }

  void Value(const std::string& key, nlohmann::ordered_json value) {
    out_->values.emplace_back(key, std::move(value));
  }

  void VisitNode(const PickleNode* node, const std::string& key, int depth) {
    switch (node->kind) {
      case PickleKind::kNone:
        return Value(key, nullptr);
      case PickleKind::kBool:
        return Value(key, node->bool_value);
      case PickleKind::kInt:
        return Value(key, node->int_value);
      case PickleKind::kBigInt:
        return Value(key, BigIntText(node->text));
      case PickleKind::kFloat:
        return Value(key, node->float_value);
      case PickleKind::kString:
        return Value(key, PrintableString(node->text));
      case PickleKind::kBytes:
        return Value(key, "<" + std::to_string(node->text.size()) + " bytes>");
      case PickleKind::kGlobal:
        return Value(key, "<global " + node->QualifiedName() + ">");
      case PickleKind::kStorage:
        return Value(key, "<storage " + node->storage_key + ">");
      case PickleKind::kTensor:
        return Tensor(node, key);
      case PickleKind::kDict:
        if (node->entries.empty()) return Value(key, nlohmann::ordered_json::object());
        for (const auto& [k, v] : node->entries) Visit(v, Join(key, KeyText(k)), depth + 1);
        return;
      case PickleKind::kList:
      case PickleKind::kTuple:
      case PickleKind::kSet:
        if (node->items.empty()) return Value(key, nlohmann::ordered_json::array());
        for (size_t k = 0; k < node->items.size(); ++k) {
          Visit(node->items[k], Join(key, std::to_string(k)), depth + 1);
        }
        return;
      case PickleKind::kObject:
        return Object(node, key, depth);
    }
  }

  void Object(const PickleNode* node, const std::string& key, int depth) {
    const PickleNode* state = node->state;
    if (IsOmegaConfContainer(node)) {
      // DictConfig / ListConfig keep their children under state['_content'].
      const PickleNode* content =
          state != nullptr && state->kind == PickleKind::kDict ? state->Get("_content") : nullptr;
      if (content != nullptr) return Visit(content, key, depth + 1);
      return Value(key, nullptr);
    }
    if (IsOmegaConfValueNode(node)) {
      const PickleNode* value =
          state != nullptr && state->kind == PickleKind::kDict ? state->Get("_val") : nullptr;
      if (value != nullptr) return Visit(value, key, depth + 1);
      return Value(key, nullptr);
    }
    // Generic inert object: its BUILD state (a dict, or (dict, slots)), then items set on it.
    bool any = false;
    const auto visit_dict = [&](const PickleNode* dict) {
      if (dict == nullptr || dict->kind != PickleKind::kDict) return;
      for (const auto& [k, v] : dict->entries) {
        Visit(v, Join(key, KeyText(k)), depth + 1);
        any = true;
      }
    };
    if (state != nullptr && state->kind == PickleKind::kTuple) {
      for (const PickleNode* part : state->items) visit_dict(part);
    } else {
      visit_dict(state);
    }
    for (const auto& [k, v] : node->entries) {
      Visit(v, Join(key, KeyText(k)), depth + 1);
      any = true;
    }
    for (size_t k = 0; k < node->items.size(); ++k) {
      Visit(node->items[k], Join(key, std::to_string(k)), depth + 1);
      any = true;
    }
    if (!any) Value(key, "<object " + node->QualifiedName() + ">");
  }

  void Tensor(const PickleNode* node, const std::string& key) {
    const PickleNode* storage = node->storage;
    SCAL3R_THROW_CHECK(storage != nullptr && storage->storage_bound)
        << what_ << ": tensor '" << key << "' refers to storage "
        << (storage != nullptr ? storage->storage_key : std::string("?")) << " whose data is missing";
    CheckpointTensor tensor;
    tensor.key = key;
    tensor.view.dtype = node->dtype;
    tensor.view.shape = node->shape;
    tensor.view.strides = node->strides;
    tensor.view.storage_offset = node->storage_offset;
    tensor.view.storage_data = storage->storage_data;
    tensor.view.storage_numel = storage->storage_numel;
    tensor.view.owner = file_;
    tensor.view.Validate(what_ + ": tensor '" + key + "'");
    out_->tensors.push_back(std::move(tensor));
  }

  const std::string& what_;
  const std::shared_ptr<const MappedFile>& file_;
  const CheckpointOptions& options_;
  Checkpoint* out_;
  std::unordered_set<const PickleNode*> on_path_;
};

Checkpoint LoadTorchZip(const std::shared_ptr<const MappedFile>& file,
                        const CheckpointOptions& options) {
  const std::string& what = file->name();
  const ZipArchive archive(file);
  const ZipRecord* pickle_record = nullptr;
  for (const ZipRecord& record : archive.records()) {
    const std::string suffix = "data.pkl";
    if (record.name.size() >= suffix.size() &&
        record.name.compare(record.name.size() - suffix.size(), suffix.size(), suffix) == 0 &&
        (record.name.size() == suffix.size() ||
         record.name[record.name.size() - suffix.size() - 1] == '/')) {
      pickle_record = &record;
      break;
    }
  }
  SCAL3R_THROW_CHECK(pickle_record != nullptr)
      << what << ": zip archive has no data.pkl record (not a torch.save file)";
  const std::string prefix = pickle_record->name.substr(0, pickle_record->name.size() - 8);
  if (const ZipRecord* byteorder = archive.Find(prefix + "byteorder")) {
    const std::string order(reinterpret_cast<const char*>(archive.Data(*byteorder)),
                            static_cast<size_t>(byteorder->size));
    SCAL3R_THROW_CHECK(order == "little")
        << what << ": byteorder '" << order << "' is not supported (only little-endian)";
  }

  std::unordered_map<std::string, const ZipRecord*> records;
  for (const ZipRecord& record : archive.records()) records[record.name] = &record;

  StorageTable storages(what);
  PickleDocument doc;
  const PersistentLoad load = [&](PickleDocument* d, PickleNode* pid) {
    PickleNode* storage = storages.Resolve(d, pid);
    if (!storage->storage_bound) {
      const std::string name = prefix + "data/" + storage->storage_key;
      const auto it = records.find(name);
      SCAL3R_THROW_CHECK(it != records.end())
          << what << ": record " << name << " (storage of a tensor) is missing";
      BindStorage(storage, archive.Data(*it->second), it->second->size, what);
    }
    return storage;
  };
  Unpickle(archive.Data(*pickle_record), static_cast<size_t>(pickle_record->size),
           what + " (" + pickle_record->name + ")", &doc, load);

  Checkpoint checkpoint;
  checkpoint.format = CheckpointFormat::kTorchZip;
  checkpoint.file = file;
  Flattener(what, file, options, &checkpoint).Visit(doc.root(), "", 0);
  return checkpoint;
}

Checkpoint LoadTorchLegacy(const std::shared_ptr<const MappedFile>& file,
                           const CheckpointOptions& options) {
  const std::string& what = file->name();
  const uint8_t* data = file->data();
  const size_t size = file->size();
  size_t pos = 0;

  PickleDocument header;
  pos += Unpickle(data + pos, size - pos, what + " (magic number)", &header);
  const PickleNode* magic = header.root();
  SCAL3R_THROW_CHECK(magic->kind == PickleKind::kBigInt &&
                     magic->text.size() == sizeof(kLegacyMagic) &&
                     std::memcmp(magic->text.data(), kLegacyMagic, sizeof(kLegacyMagic)) == 0)
      << what << ": not a torch.save file (wrong magic number)";
  pos += Unpickle(data + pos, size - pos, what + " (protocol version)", &header);
  SCAL3R_THROW_CHECK(header.root()->kind == PickleKind::kInt &&
                     header.root()->int_value == kLegacyProtocolVersion)
      << what << ": unsupported legacy protocol version";
  pos += Unpickle(data + pos, size - pos, what + " (sys info)", &header);
  const PickleNode* sys_info = header.root();
  if (sys_info->kind == PickleKind::kDict) {
    const PickleNode* little = sys_info->Get("little_endian");
    SCAL3R_THROW_CHECK(little == nullptr ||
                       (little->kind == PickleKind::kBool && little->bool_value))
        << what << ": big-endian checkpoints are not supported";
  }

  StorageTable storages(what);
  PickleDocument doc;
  const PersistentLoad load = [&](PickleDocument* d, PickleNode* pid) {
    return storages.Resolve(d, pid);
  };
  pos += Unpickle(data + pos, size - pos, what + " (data)", &doc, load);
  PickleNode* root = doc.root();

  PickleDocument keys_doc;
  pos += Unpickle(data + pos, size - pos, what + " (storage keys)", &keys_doc);
  const PickleNode* keys = keys_doc.root();
  SCAL3R_THROW_CHECK(keys->kind == PickleKind::kList)
      << what << ": legacy storage key list is missing";
  for (const PickleNode* key : keys->items) {
    SCAL3R_THROW_CHECK(key->kind == PickleKind::kString) << what << ": storage key is not a string";
    SCAL3R_THROW_CHECK(size - pos >= 8)
        << what << ": file ends before the element count of storage " << key->text;
    int64_t numel = 0;
    std::memcpy(&numel, data + pos, 8);
    pos += 8;
    PickleNode* storage = storages.Find(key->text);
    SCAL3R_THROW_CHECK(storage != nullptr)
        << what << ": storage " << key->text << " is stored but never used";
    SCAL3R_THROW_CHECK(numel == storage->storage_numel)
        << what << ": storage " << key->text << " holds " << numel << " elements, the pickle says "
        << storage->storage_numel;
    const uint64_t nbytes = static_cast<uint64_t>(numel) * DTypeSize(storage->dtype);
    SCAL3R_THROW_CHECK(numel >= 0 && nbytes <= size - pos)
        << what << ": file ends inside storage " << key->text << " (needs " << nbytes
        << " bytes, " << (size - pos) << " left)";
    BindStorage(storage, data + pos, nbytes, what);
    pos += static_cast<size_t>(nbytes);
  }
  Checkpoint checkpoint;
  checkpoint.format = CheckpointFormat::kTorchLegacy;
  checkpoint.file = file;
  Flattener(what, file, options, &checkpoint).Visit(root, "", 0);
  return checkpoint;
}

}  // namespace

std::string ToString(CheckpointFormat format) {
  switch (format) {
    case CheckpointFormat::kTorchZip:
      return "torch-zip";
    case CheckpointFormat::kTorchLegacy:
      return "torch-legacy";
    case CheckpointFormat::kSafetensors:
      return "safetensors";
  }
  return "unknown";
}

const CheckpointTensor* Checkpoint::FindTensor(const std::string& key) const {
  for (const CheckpointTensor& t : tensors) {
    if (t.key == key) return &t;
  }
  return nullptr;
}

const nlohmann::ordered_json* Checkpoint::FindValue(const std::string& key) const {
  for (const auto& [k, v] : values) {
    if (k == key) return &v;
  }
  return nullptr;
}

std::optional<std::string> Checkpoint::ModelString() const {
  if (const auto* v = FindValue("args/model"); v != nullptr && v->is_string()) {
    return v->get<std::string>();
  }
  for (const auto& [k, v] : metadata) {
    if (k == "model") return v;
  }
  return std::nullopt;
}

Checkpoint LoadCheckpoint(std::shared_ptr<const MappedFile> file,
                          const CheckpointOptions& options) {
  const uint8_t* data = file->data();
  const size_t size = file->size();
  if (ZipArchive::LooksLikeZip(data, size)) return LoadTorchZip(file, options);
  // Legacy files start with PROTO 2 and the LONG1 magic number (10 bytes).
  if (size >= 4 && data[0] == 0x80 && data[1] == 0x02 && data[2] == 0x8a && data[3] == 0x0a) {
    return LoadTorchLegacy(file, options);
  }
  if (LooksLikeSafetensors(data, size)) return ReadSafetensors(file);
  SCAL3R_THROW() << file->name()
                 << ": unknown checkpoint format (expected a torch.save zip or legacy file, or "
                    "safetensors)";
}

Checkpoint LoadCheckpoint(const std::filesystem::path& path, const CheckpointOptions& options) {
  return LoadCheckpoint(MappedFile::Open(path), options);
}

}  // namespace scal3r
