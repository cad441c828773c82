#include "scal3r/io/pickle.h"

#include <cerrno>
#include <charconv>
#include <cstdlib>
#include <cstring>
#include <unordered_map>

#include "scal3r/util/logging.h"

namespace scal3r {

PickleNode* PickleNode::Get(const std::string& key) const {
  for (const auto& [k, v] : entries) {
    if (k != nullptr && k->kind == PickleKind::kString && k->text == key) return v;
  }
  return nullptr;
}

PickleNode* PickleDocument::New(PickleKind kind) {
  nodes_.emplace_back();
  nodes_.back().kind = kind;
  return &nodes_.back();
}

namespace {

// Opcodes of pickle protocols 0-5 (Lib/pickle.py).
enum Opcode : uint8_t {
  kMark = '(',
  kStop = '.',
  kPop = '0',
  kPopMark = '1',
  kDup = '2',
  kFloat = 'F',
  kInt = 'I',
  kBinInt = 'J',
  kBinInt1 = 'K',
  kLong = 'L',
  kBinInt2 = 'M',
  kNone = 'N',
  kPersId = 'P',
  kBinPersId = 'Q',
  kReduce = 'R',
  kString = 'S',
  kBinString = 'T',
  kShortBinString = 'U',
  kUnicode = 'V',
  kBinUnicode = 'X',
  kAppend = 'a',
  kBuild = 'b',
  kGlobal = 'c',
  kDict = 'd',
  kEmptyDict = '}',
  kAppends = 'e',
  kGet = 'g',
  kBinGet = 'h',
  kInst = 'i',
  kLongBinGet = 'j',
  kList = 'l',
  kEmptyList = ']',
  kObj = 'o',
  kPut = 'p',
  kBinPut = 'q',
  kLongBinPut = 'r',
  kSetItem = 's',
  kTuple = 't',
  kEmptyTuple = ')',
  kSetItems = 'u',
  kBinFloat = 'G',
  kProto = 0x80,
  kNewObj = 0x81,
  kExt1 = 0x82,
  kExt2 = 0x83,
  kExt4 = 0x84,
  kTuple1 = 0x85,
  kTuple2 = 0x86,
  kTuple3 = 0x87,
  kNewTrue = 0x88,
  kNewFalse = 0x89,
  kLong1 = 0x8a,
  kLong4 = 0x8b,
  kBinBytes = 'B',
  kShortBinBytes = 'C',
  kShortBinUnicode = 0x8c,
  kBinUnicode8 = 0x8d,
  kBinBytes8 = 0x8e,
  kEmptySet = 0x8f,
  kAddItems = 0x90,
  kFrozenSet = 0x91,
  kNewObjEx = 0x92,
  kStackGlobal = 0x93,
  kMemoize = 0x94,
  kFrame = 0x95,
  kByteArray8 = 0x96,
  kNextBuffer = 0x97,
  kReadOnlyBuffer = 0x98,
};

class Unpickler {
 public:
  Unpickler(const uint8_t* data, size_t size, const std::string& what, PickleDocument* doc,
            const PersistentLoad& persistent_load, const PickleOptions& options)
      : data_(data),
        size_(size),
        what_(what),
        doc_(doc),
        persistent_load_(persistent_load),
        options_(options) {}

  size_t Run() {
    while (true) {
      const size_t op_pos = pos_;
      const uint8_t op = Byte();
      switch (op) {
        case kProto: {
          const uint8_t protocol = Byte();
          SCAL3R_THROW_CHECK(protocol <= 5)
              << what_ << ": unsupported pickle protocol " << int(protocol);
          break;
        }
        case kFrame:
          Take(8);
          break;
        case kStop: {
          doc_->set_root(Pop());
          return pos_;
        }
        case kMark:
          SCAL3R_THROW_CHECK(marks_.size() < options_.max_stack_size)
              << what_ << ": too many marks";
          marks_.push_back(stack_.size());
          break;
        case kPop:
          if (stack_.size() > Floor()) {
            stack_.pop_back();
          } else {
            PopMark();
          }
          break;
        case kPopMark:
          stack_.resize(PopMark());
          break;
        case kDup:
          Push(Top());
          break;
        case kNone:
          Push(New(PickleKind::kNone));
          break;
        case kNewTrue:
        case kNewFalse: {
          PickleNode* n = New(PickleKind::kBool);
          n->bool_value = op == kNewTrue;
          Push(n);
          break;
        }
        case kInt: {
          const std::string line = Line();
          if (line == "00" || line == "01") {
            PickleNode* n = New(PickleKind::kBool);
            n->bool_value = line == "01";
            Push(n);
          } else {
            Push(IntFromText(line, op_pos));
          }
          break;
        }
        case kBinInt:
          Push(IntNode(static_cast<int32_t>(LittleEndian(4))));
          break;
        case kBinInt1:
          Push(IntNode(Byte()));
          break;
        case kBinInt2:
          Push(IntNode(static_cast<int64_t>(LittleEndian(2))));
          break;
        case kLong: {
          std::string line = Line();
          if (!line.empty() && line.back() == 'L') line.pop_back();
          Push(IntFromText(line, op_pos));
          break;
        }
        case kLong1:
          Push(LongFromBytes(Byte()));
          break;
        case kLong4: {
          const int32_t n = static_cast<int32_t>(LittleEndian(4));
          SCAL3R_THROW_CHECK(n >= 0) << what_ << ": LONG4 with negative byte count at offset "
                                     << op_pos;
          Push(LongFromBytes(static_cast<size_t>(n)));
          break;
        }
        case kFloat: {
          const std::string line = Line();
          char* end = nullptr;
          errno = 0;
          const double value = std::strtod(line.c_str(), &end);
          SCAL3R_THROW_CHECK(end != line.c_str() && *end == '\0')
              << what_ << ": bad FLOAT '" << line << "' at offset " << op_pos;
          PickleNode* n = New(PickleKind::kFloat);
          n->float_value = value;
          Push(n);
          break;
        }
        case kBinFloat: {
          uint64_t bits = 0;
          const uint8_t* p = Take(8);
          for (int k = 0; k < 8; ++k) bits = (bits << 8) | p[k];  // big-endian
          PickleNode* n = New(PickleKind::kFloat);
          std::memcpy(&n->float_value, &bits, sizeof(double));
          Push(n);
          break;
        }
        case kString: {
          std::string line = Line();
          SCAL3R_THROW_CHECK(line.size() >= 2 && (line[0] == '\'' || line[0] == '"') &&
                             line.back() == line[0])
              << what_ << ": STRING opcode argument must be quoted at offset " << op_pos;
          Push(TextNode(PickleKind::kString, line.substr(1, line.size() - 2)));
          break;
        }
        case kBinString: {
          const int32_t n = static_cast<int32_t>(LittleEndian(4));
          SCAL3R_THROW_CHECK(n >= 0) << what_ << ": BINSTRING with negative length at offset "
                                     << op_pos;
          Push(Text(PickleKind::kString, static_cast<size_t>(n)));
          break;
        }
        case kShortBinString:
          Push(Text(PickleKind::kString, Byte()));
          break;
        case kUnicode:
          Push(TextNode(PickleKind::kString, Line()));
          break;
        case kBinUnicode:
          Push(Text(PickleKind::kString, LittleEndian(4)));
          break;
        case kShortBinUnicode:
          Push(Text(PickleKind::kString, Byte()));
          break;
        case kBinUnicode8:
          Push(Text(PickleKind::kString, LittleEndian(8)));
          break;
        case kBinBytes:
          Push(Text(PickleKind::kBytes, LittleEndian(4)));
          break;
        case kShortBinBytes:
          Push(Text(PickleKind::kBytes, Byte()));
          break;
        case kBinBytes8:
        case kByteArray8:
          Push(Text(PickleKind::kBytes, LittleEndian(8)));
          break;
        case kEmptyList:
          Push(New(PickleKind::kList));
          break;
        case kEmptyTuple:
          Push(New(PickleKind::kTuple));
          break;
        case kEmptyDict:
          Push(New(PickleKind::kDict));
          break;
        case kEmptySet:
          Push(New(PickleKind::kSet));
          break;
        case kList:
        case kTuple:
        case kFrozenSet: {
          PickleNode* n = New(op == kList ? PickleKind::kList
                                          : (op == kTuple ? PickleKind::kTuple : PickleKind::kSet));
          n->items = PopToMark();
          Push(n);
          break;
        }
        case kTuple1:
        case kTuple2:
        case kTuple3: {
          const size_t count = static_cast<size_t>(op - kTuple1 + 1);
          SCAL3R_THROW_CHECK(stack_.size() >= count + Floor())
              << what_ << ": TUPLE" << count << " on a short stack at offset " << op_pos;
          PickleNode* n = New(PickleKind::kTuple);
          n->items.assign(stack_.end() - static_cast<long>(count), stack_.end());
          stack_.resize(stack_.size() - count);
          Push(n);
          break;
        }
        case kDict: {
          const std::vector<PickleNode*> items = PopToMark();
          SCAL3R_THROW_CHECK(items.size() % 2 == 0)
              << what_ << ": DICT with an odd number of items at offset " << op_pos;
          PickleNode* n = New(PickleKind::kDict);
          for (size_t k = 0; k < items.size(); k += 2) SetItem(n, items[k], items[k + 1], op_pos);
          Push(n);
          break;
        }
        case kAppend: {
          PickleNode* value = Pop();
          Append(Top(), value, op_pos);
          break;
        }
        case kAppends: {
          const std::vector<PickleNode*> items = PopToMark();
          PickleNode* target = Top();
          for (PickleNode* item : items) Append(target, item, op_pos);
          break;
        }
        case kAddItems: {
          const std::vector<PickleNode*> items = PopToMark();
          PickleNode* target = Top();
          SCAL3R_THROW_CHECK(target->kind == PickleKind::kSet)
              << what_ << ": ADDITEMS on a non-set at offset " << op_pos;
          target->items.insert(target->items.end(), items.begin(), items.end());
          break;
        }
        case kSetItem: {
          PickleNode* value = Pop();
          PickleNode* key = Pop();
          SetItem(Top(), key, value, op_pos);
          break;
        }
        case kSetItems: {
          const std::vector<PickleNode*> items = PopToMark();
          SCAL3R_THROW_CHECK(items.size() % 2 == 0)
              << what_ << ": SETITEMS with an odd number of items at offset " << op_pos;
          PickleNode* target = Top();
          for (size_t k = 0; k < items.size(); k += 2) {
            SetItem(target, items[k], items[k + 1], op_pos);
          }
          break;
        }
        case kGlobal: {
          const std::string module = Line();
          const std::string name = Line();
          Push(GlobalNode(module, name));
          break;
        }
        case kStackGlobal: {
          PickleNode* name = Pop();
          PickleNode* module = Pop();
          SCAL3R_THROW_CHECK(name->kind == PickleKind::kString &&
                             module->kind == PickleKind::kString)
              << what_ << ": STACK_GLOBAL needs two strings at offset " << op_pos;
          Push(GlobalNode(module->text, name->text));
          break;
        }
        case kReduce: {
          PickleNode* args = Pop();
          PickleNode* callable = Pop();
          Push(Call(callable, args, op_pos));
          break;
        }
        case kNewObj: {
          PickleNode* args = Pop();
          PickleNode* cls = Pop();
          Push(NewObject(cls, args, op_pos));
          break;
        }
        case kNewObjEx: {
          Pop();  // kwargs: kept out of the inert object
          PickleNode* args = Pop();
          PickleNode* cls = Pop();
          Push(NewObject(cls, args, op_pos));
          break;
        }
        case kInst: {
          const std::string module = Line();
          const std::string name = Line();
          PickleNode* args = New(PickleKind::kTuple);
          args->items = PopToMark();
          Push(Call(GlobalNode(module, name), args, op_pos));
          break;
        }
        case kObj: {
          std::vector<PickleNode*> items = PopToMark();
          SCAL3R_THROW_CHECK(!items.empty()) << what_ << ": OBJ without a class at offset "
                                             << op_pos;
          PickleNode* args = New(PickleKind::kTuple);
          args->items.assign(items.begin() + 1, items.end());
          Push(NewObject(items[0], args, op_pos));
          break;
        }
        case kBuild: {
          PickleNode* state = Pop();
          Build(Top(), state);
          break;
        }
        case kPut:
          Memo(ParseIndex(Line(), op_pos));
          break;
        case kBinPut:
          Memo(Byte());
          break;
        case kLongBinPut:
          Memo(LittleEndian(4));
          break;
        case kMemoize:
          Memo(memo_.size());
          break;
        case kGet:
          Push(Recall(ParseIndex(Line(), op_pos), op_pos));
          break;
        case kBinGet:
          Push(Recall(Byte(), op_pos));
          break;
        case kLongBinGet:
          Push(Recall(LittleEndian(4), op_pos));
          break;
        case kPersId:
          Push(LoadPersistent(TextNode(PickleKind::kString, Line()), op_pos));
          break;
        case kBinPersId:
          Push(LoadPersistent(Pop(), op_pos));
          break;
        case kExt1:
        case kExt2:
        case kExt4:
        case kNextBuffer:
        case kReadOnlyBuffer:
        default:
          SCAL3R_THROW() << what_ << ": unsupported or invalid pickle opcode 0x" << std::hex
                         << int(op) << std::dec << " at offset " << op_pos;
      }
    }
  }

 private:
  // --- input ---
  const uint8_t* Take(size_t n) {
    SCAL3R_THROW_CHECK(n <= size_ - pos_)
        << what_ << ": pickle data ends early (needed " << n << " bytes at offset " << pos_
        << " of " << size_ << ")";
    const uint8_t* p = data_ + pos_;
    pos_ += n;
    return p;
  }
  uint8_t Byte() { return *Take(1); }
  uint64_t LittleEndian(size_t n) {
    const uint8_t* p = Take(n);
    uint64_t value = 0;
    for (size_t k = n; k-- > 0;) value = (value << 8) | p[k];
    return value;
  }
  std::string Line() {
    const size_t start = pos_;
    const void* newline = std::memchr(data_ + pos_, '\n', size_ - pos_);
    SCAL3R_THROW_CHECK(newline != nullptr)
        << what_ << ": pickle data ends inside a text argument at offset " << start;
    const size_t end = static_cast<size_t>(static_cast<const uint8_t*>(newline) - data_);
    SCAL3R_THROW_CHECK(end - start <= options_.max_string_bytes)
        << what_ << ": text argument too long at offset " << start;
    pos_ = end + 1;
    std::string line(reinterpret_cast<const char*>(data_ + start), end - start);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    return line;
  }

  // --- stack ---
  size_t Floor() const { return marks_.empty() ? 0 : marks_.back(); }
  void Push(PickleNode* node) {
    SCAL3R_THROW_CHECK(stack_.size() < options_.max_stack_size)
        << what_ << ": pickle stack exceeds " << options_.max_stack_size << " entries";
    stack_.push_back(node);
  }
  PickleNode* Pop() {
    SCAL3R_THROW_CHECK(stack_.size() > Floor())
        << what_ << ": malformed pickle: pop from an empty stack at offset " << pos_ - 1;
    PickleNode* node = stack_.back();
    stack_.pop_back();
    return node;
  }
  PickleNode* Top() const {
    SCAL3R_THROW_CHECK(stack_.size() > Floor())
        << what_ << ": malformed pickle: empty stack at offset " << pos_ - 1;
    return stack_.back();
  }
  size_t PopMark() {
    SCAL3R_THROW_CHECK(!marks_.empty())
        << what_ << ": malformed pickle: no MARK at offset " << pos_ - 1;
    const size_t mark = marks_.back();
    marks_.pop_back();
    return mark;
  }
  std::vector<PickleNode*> PopToMark() {
    const size_t mark = PopMark();
    std::vector<PickleNode*> items(stack_.begin() + static_cast<long>(mark), stack_.end());
    stack_.resize(mark);
    return items;
  }

  // --- memo ---
  void Memo(uint64_t index) {
    SCAL3R_THROW_CHECK(memo_.size() < options_.max_memo_entries || memo_.count(index) > 0)
        << what_ << ": pickle memo exceeds " << options_.max_memo_entries << " entries";
    memo_[index] = Top();
  }
  PickleNode* Recall(uint64_t index, size_t op_pos) {
    const auto it = memo_.find(index);
    SCAL3R_THROW_CHECK(it != memo_.end())
        << what_ << ": pickle refers to memo entry " << index << " that was never stored (offset "
        << op_pos << ")";
    return it->second;
  }
  uint64_t ParseIndex(const std::string& text, size_t op_pos) {
    uint64_t value = 0;
    const auto r = std::from_chars(text.data(), text.data() + text.size(), value);
    SCAL3R_THROW_CHECK(r.ec == std::errc() && r.ptr == text.data() + text.size())
        << what_ << ": bad memo index '" << text << "' at offset " << op_pos;
    return value;
  }

  // --- values ---
  PickleNode* New(PickleKind kind) {
    SCAL3R_THROW_CHECK(doc_->num_nodes() < options_.max_nodes)
        << what_ << ": pickle creates more than " << options_.max_nodes << " objects";
    return doc_->New(kind);
  }
  PickleNode* IntNode(int64_t value) {
    PickleNode* n = New(PickleKind::kInt);
    n->int_value = value;
    return n;
  }
  PickleNode* TextNode(PickleKind kind, std::string text) {
    PickleNode* n = New(kind);
    n->text = std::move(text);
    return n;
  }
  PickleNode* Text(PickleKind kind, uint64_t length) {
    SCAL3R_THROW_CHECK(length <= options_.max_string_bytes)
        << what_ << ": string of " << length << " bytes exceeds the limit";
    const uint8_t* p = Take(static_cast<size_t>(length));
    return TextNode(kind, std::string(reinterpret_cast<const char*>(p), static_cast<size_t>(length)));
  }
  PickleNode* IntFromText(const std::string& text, size_t op_pos) {
    int64_t value = 0;
    const char* begin = text.data();
    if (!text.empty() && text[0] == '+') ++begin;
    const auto r = std::from_chars(begin, text.data() + text.size(), value);
    SCAL3R_THROW_CHECK(r.ec == std::errc() && r.ptr == text.data() + text.size())
        << what_ << ": integer '" << text << "' at offset " << op_pos
        << " is malformed or outside int64";
    return IntNode(value);
  }
  PickleNode* LongFromBytes(size_t n) {
    SCAL3R_THROW_CHECK(n <= options_.max_string_bytes) << what_ << ": integer too long";
    const uint8_t* p = Take(n);
    if (n > 8) {
      return TextNode(PickleKind::kBigInt, std::string(reinterpret_cast<const char*>(p), n));
    }
    uint64_t value = 0;
    for (size_t k = n; k-- > 0;) value = (value << 8) | p[k];
    if (n > 0 && n < 8 && (p[n - 1] & 0x80)) value |= ~uint64_t{0} << (8 * n);  // sign-extend
    return IntNode(static_cast<int64_t>(value));
  }
  PickleNode* GlobalNode(const std::string& module, const std::string& name) {
    PickleNode* n = New(PickleKind::kGlobal);
    n->module = module == "__builtin__" ? "builtins" : module;
    n->name = name;
    return n;
  }

  void Append(PickleNode* target, PickleNode* value, size_t op_pos) {
    SCAL3R_THROW_CHECK(target->kind == PickleKind::kList || target->kind == PickleKind::kObject)
        << what_ << ": APPEND to a non-list at offset " << op_pos;
    target->items.push_back(value);
  }
  void SetItem(PickleNode* target, PickleNode* key, PickleNode* value, size_t op_pos) {
    SCAL3R_THROW_CHECK(target->kind == PickleKind::kDict || target->kind == PickleKind::kObject)
        << what_ << ": SETITEM on a non-dict at offset " << op_pos;
    if (key->kind == PickleKind::kString) {
      for (auto& entry : target->entries) {
        if (entry.first->kind == PickleKind::kString && entry.first->text == key->text) {
          entry.second = value;
          return;
        }
      }
    }
    target->entries.emplace_back(key, value);
  }
  void Build(PickleNode* target, PickleNode* state) {
    if (target->kind != PickleKind::kObject) return;  // e.g. tensor attributes: nothing to keep
    if (target->state != nullptr && target->state->kind == PickleKind::kDict &&
        state->kind == PickleKind::kDict) {
      target->state->entries.insert(target->state->entries.end(), state->entries.begin(),
                                    state->entries.end());
    } else {
      target->state = state;
    }
  }

  static bool Is(const PickleNode* callable, const char* module, const char* name) {
    return callable->kind == PickleKind::kGlobal && callable->module == module &&
           callable->name == name;
  }

  PickleNode* Arg(PickleNode* args, size_t k, size_t op_pos, const char* what) {
    SCAL3R_THROW_CHECK(args->kind == PickleKind::kTuple && args->items.size() > k)
        << what_ << ": " << what << " called with too few arguments at offset " << op_pos;
    return args->items[k];
  }
  std::vector<int64_t> IntTuple(PickleNode* node, size_t op_pos, const char* what) {
    SCAL3R_THROW_CHECK(node->kind == PickleKind::kTuple || node->kind == PickleKind::kList)
        << what_ << ": tensor " << what << " is not a tuple at offset " << op_pos;
    std::vector<int64_t> values;
    for (const PickleNode* item : node->items) {
      SCAL3R_THROW_CHECK(item->kind == PickleKind::kInt)
          << what_ << ": tensor " << what << " holds a non-integer at offset " << op_pos;
      values.push_back(item->int_value);
    }
    return values;
  }

  PickleNode* RebuildTensor(PickleNode* args, size_t op_pos) {
    PickleNode* storage = Arg(args, 0, op_pos, "_rebuild_tensor");
    SCAL3R_THROW_CHECK(storage->kind == PickleKind::kStorage)
        << what_ << ": tensor rebuilt from something that is not a storage at offset " << op_pos;
    PickleNode* offset = Arg(args, 1, op_pos, "_rebuild_tensor");
    SCAL3R_THROW_CHECK(offset->kind == PickleKind::kInt)
        << what_ << ": tensor storage offset is not an integer at offset " << op_pos;
    PickleNode* tensor = New(PickleKind::kTensor);
    tensor->storage = storage;
    tensor->dtype = storage->dtype;
    tensor->storage_offset = offset->int_value;
    tensor->shape = IntTuple(Arg(args, 2, op_pos, "_rebuild_tensor"), op_pos, "size");
    tensor->strides = IntTuple(Arg(args, 3, op_pos, "_rebuild_tensor"), op_pos, "stride");
    SCAL3R_THROW_CHECK(tensor->shape.size() == tensor->strides.size())
        << what_ << ": tensor size and stride differ in length at offset " << op_pos;
    return tensor;
  }

  // Calling a global: data meaning for the whitelist, an inert object for everything else.
  PickleNode* Call(PickleNode* callable, PickleNode* args, size_t op_pos) {
    SCAL3R_THROW_CHECK(++call_depth_ < 64) << what_ << ": calls nested too deeply";
    PickleNode* result = CallImpl(callable, args, op_pos);
    --call_depth_;
    return result;
  }
  PickleNode* CallImpl(PickleNode* callable, PickleNode* args, size_t op_pos) {
    if (Is(callable, "torch._utils", "_rebuild_tensor_v2") ||
        Is(callable, "torch._utils", "_rebuild_tensor")) {
      return RebuildTensor(args, op_pos);
    }
    if (Is(callable, "torch._utils", "_rebuild_parameter") ||
        Is(callable, "torch._utils", "_rebuild_parameter_with_state")) {
      return Arg(args, 0, op_pos, "_rebuild_parameter");
    }
    if (Is(callable, "torch._tensor", "_rebuild_from_type_v2")) {
      return Call(Arg(args, 0, op_pos, "_rebuild_from_type_v2"),
                  Arg(args, 2, op_pos, "_rebuild_from_type_v2"), op_pos);
    }
    if (Is(callable, "collections", "OrderedDict") || Is(callable, "builtins", "dict") ||
        Is(callable, "collections", "defaultdict")) {
      PickleNode* dict = New(PickleKind::kDict);
      // OrderedDict([(k, v), ...]) carries its items as a list of pairs.
      if (!Is(callable, "collections", "defaultdict") && args->kind == PickleKind::kTuple &&
          !args->items.empty() && args->items[0]->kind == PickleKind::kList) {
        for (PickleNode* pair : args->items[0]->items) {
          if ((pair->kind == PickleKind::kTuple || pair->kind == PickleKind::kList) &&
              pair->items.size() == 2) {
            SetItem(dict, pair->items[0], pair->items[1], op_pos);
          }
        }
      }
      return dict;
    }
    if (Is(callable, "builtins", "set") || Is(callable, "builtins", "frozenset") ||
        Is(callable, "builtins", "list") || Is(callable, "builtins", "tuple") ||
        Is(callable, "torch", "Size")) {
      const PickleKind kind = callable->name == "list"
                                  ? PickleKind::kList
                                  : ((callable->name == "tuple" || callable->name == "Size")
                                         ? PickleKind::kTuple
                                         : PickleKind::kSet);
      PickleNode* out = New(kind);
      if (args->kind == PickleKind::kTuple && !args->items.empty() &&
          (args->items[0]->kind == PickleKind::kList || args->items[0]->kind == PickleKind::kTuple ||
           args->items[0]->kind == PickleKind::kSet)) {
        out->items = args->items[0]->items;
      }
      return out;
    }
    if (Is(callable, "_codecs", "encode")) {
      // Protocol 2 writes bytes as _codecs.encode(text, 'latin1'): code points < 256 -> bytes.
      PickleNode* text = Arg(args, 0, op_pos, "_codecs.encode");
      SCAL3R_THROW_CHECK(text->kind == PickleKind::kString)
          << what_ << ": _codecs.encode of a non-string at offset " << op_pos;
      return TextNode(PickleKind::kBytes, Latin1FromUtf8(text->text, op_pos));
    }
    return NewObject(callable, args, op_pos);
  }

  PickleNode* NewObject(PickleNode* cls, PickleNode* args, size_t op_pos) {
    if (Is(cls, "collections", "OrderedDict") || Is(cls, "builtins", "dict") ||
        Is(cls, "collections", "defaultdict")) {
      return New(PickleKind::kDict);
    }
    PickleNode* object = New(PickleKind::kObject);
    if (cls->kind == PickleKind::kGlobal || cls->kind == PickleKind::kObject) {
      object->module = cls->module;
      object->name = cls->name;
    } else {
      object->module = "?";
      object->name = "?";
    }
    object->args = args;
    return object;
  }

  std::string Latin1FromUtf8(const std::string& text, size_t op_pos) {
    std::string out;
    for (size_t k = 0; k < text.size();) {
      const uint8_t c = static_cast<uint8_t>(text[k]);
      if (c < 0x80) {
        out.push_back(static_cast<char>(c));
        k += 1;
      } else {
        SCAL3R_THROW_CHECK((c & 0xe0) == 0xc0 && k + 1 < text.size() && c <= 0xc3)
            << what_ << ": _codecs.encode argument is not latin-1 at offset " << op_pos;
        out.push_back(static_cast<char>(((c & 0x1f) << 6) | (static_cast<uint8_t>(text[k + 1]) & 0x3f)));
        k += 2;
      }
    }
    return out;
  }

  PickleNode* LoadPersistent(PickleNode* pid, size_t op_pos) {
    SCAL3R_THROW_CHECK(persistent_load_ != nullptr)
        << what_ << ": unexpected persistent id at offset " << op_pos;
    PickleNode* node = persistent_load_(doc_, pid);
    SCAL3R_THROW_CHECK(node != nullptr)
        << what_ << ": unresolved persistent id at offset " << op_pos;
    return node;
  }

  const uint8_t* data_;
  size_t size_;
  size_t pos_ = 0;
  const std::string& what_;
  PickleDocument* doc_;
  const PersistentLoad& persistent_load_;
  const PickleOptions& options_;
  std::vector<PickleNode*> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, PickleNode*> memo_;
  int call_depth_ = 0;
};

}  // namespace

size_t Unpickle(const uint8_t* data, size_t size, const std::string& what, PickleDocument* doc,
                const PersistentLoad& persistent_load, const PickleOptions& options) {
  Unpickler unpickler(data, size, what, doc, persistent_load, options);
  return unpickler.Run();
}

}  // namespace scal3r
