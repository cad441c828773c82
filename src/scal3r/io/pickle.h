// A pickle machine for what torch.save writes (protocols 2-5), that executes nothing.
//
// Every value becomes a node of a PickleDocument. Globals are never imported: a GLOBAL opcode
// yields an inert kGlobal node naming module and attribute, and calling it (REDUCE, NEWOBJ) only
// builds data. A whitelist gives a few callables their data meaning: collections.OrderedDict and
// defaultdict become dicts, torch._utils._rebuild_tensor_v2 / _rebuild_tensor / _rebuild_parameter
// become tensors, torch.Size a tuple, _codecs.encode bytes, builtins set/frozenset sets. Any other
// call (omegaconf DictConfig and its nodes, argparse.Namespace, enums, Lightning objects) yields a
// kObject that keeps its class name, arguments, BUILD state and appended items for inspection.
// Persistent ids (torch storages) are handed to the caller's PersistentLoad, which returns a node.
//
// Limits guard against hostile input: memo size, stack size, nesting depth, string lengths are
// bounded, every read is bounds-checked, and unsupported opcodes are errors.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "scal3r/io/tensor_view.h"

namespace scal3r {

enum class PickleKind {
  kNone,
  kBool,
  kInt,     // fits int64
  kBigInt,  // longer than 8 bytes: `text` holds the little-endian two's-complement bytes
  kFloat,
  kString,  // UTF-8 (or Python 2 str bytes)
  kBytes,
  kList,
  kTuple,
  kDict,
  kSet,
  kGlobal,   // module + name, never imported
  kObject,   // an inert instance of `module.name`
  kStorage,  // a torch storage from a persistent id
  kTensor,   // a view of a kStorage
};

struct PickleNode {
  PickleKind kind = PickleKind::kNone;
  bool bool_value = false;
  int64_t int_value = 0;
  double float_value = 0.0;
  std::string text;  // kString, kBytes, kBigInt
  // kList, kTuple, kSet: elements. kObject: items appended with APPEND(S).
  std::vector<PickleNode*> items;
  // kDict: entries in insertion order (a repeated key replaces the value in place).
  // kObject: items set with SETITEM(S).
  std::vector<std::pair<PickleNode*, PickleNode*>> entries;
  // kGlobal, kObject (its class), kStorage (its storage class): module and attribute name.
  std::string module;
  std::string name;
  PickleNode* args = nullptr;   // kObject: the call's argument tuple
  PickleNode* state = nullptr;  // kObject: the BUILD state
  // kStorage: dtype, key, numel and bytes (set by the loader; may be bound after unpickling).
  DType dtype = DType::kFloat32;
  std::string storage_key;
  int64_t storage_numel = 0;
  const uint8_t* storage_data = nullptr;
  bool storage_bound = false;
  // kTensor: storage + geometry.
  PickleNode* storage = nullptr;
  std::vector<int64_t> shape;
  std::vector<int64_t> strides;
  int64_t storage_offset = 0;

  // "module.name" of a kGlobal / kObject.
  std::string QualifiedName() const { return module + "." + name; }
  // For kDict: the value stored under string key `key`, or nullptr.
  PickleNode* Get(const std::string& key) const;
};

// Owns every node of one unpickled object graph (nodes may form cycles through the memo).
class PickleDocument {
 public:
  PickleNode* New(PickleKind kind);
  PickleNode* root() const { return root_; }
  void set_root(PickleNode* root) { root_ = root; }
  size_t num_nodes() const { return nodes_.size(); }

 private:
  std::deque<PickleNode> nodes_;
  PickleNode* root_ = nullptr;
};

struct PickleOptions {
  size_t max_memo_entries = size_t{1} << 24;
  size_t max_stack_size = size_t{1} << 26;
  size_t max_nodes = size_t{1} << 27;
  // The longest string, bytes or big int accepted, in bytes.
  size_t max_string_bytes = size_t{1} << 30;
};

// Turns a persistent id (the object after PERSID / BINPERSID) into a node. `doc` creates nodes.
using PersistentLoad = std::function<PickleNode*(PickleDocument* doc, PickleNode* pid)>;

// Unpickles `size` bytes at `data`; the result is doc->root(). Returns the number of bytes used
// (up to and including STOP), so consecutive pickles can be read from one buffer. `what` names the
// input in errors. Throws scal3r::Error for malformed or unsupported input. Without a
// PersistentLoad, persistent ids are an error.
size_t Unpickle(const uint8_t* data, size_t size, const std::string& what, PickleDocument* doc,
                const PersistentLoad& persistent_load = nullptr,
                const PickleOptions& options = PickleOptions());

}  // namespace scal3r
