#include "scal3r/io/pickle.h"

#include <string>

#include <gtest/gtest.h>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

using namespace std::string_literals;

// Hand-assembled pickles (protocol 2 unless noted), byte for byte as CPython writes them.
PickleNode* Load(const std::string& bytes, PickleDocument* doc) {
  const size_t used = Unpickle(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(),
                               "test pickle", doc);
  EXPECT_EQ(used, bytes.size());
  return doc->root();
}

std::string P(std::initializer_list<int> bytes) {
  std::string s;
  for (int b : bytes) s.push_back(static_cast<char>(b));
  return s;
}

TEST(Pickle, ScalarsAndContainers) {
  PickleDocument doc;
  // {'a': [1, -2, 300, 70000], 'b': (True, None, 0.5), 'c': 'hé'}
  const std::string bytes =
      P({0x80, 0x02, '}', 'q', 0, '(', 'X', 1, 0, 0, 0, 'a', ']', 'q', 1, '(', 'K', 1, 'J', 0xfe,
         0xff, 0xff, 0xff, 'M', 0x2c, 0x01, 'J', 0x70, 0x11, 0x01, 0x00, 'e', 'X', 1, 0, 0, 0, 'b',
         0x88, 'N', 'G', 0x3f, 0xe0, 0, 0, 0, 0, 0, 0, 0x87, 'q', 2, 'X', 1, 0, 0, 0, 'c', 'X', 3,
         0, 0, 0, 'h', 0xc3, 0xa9, 'u', '.'});
  const PickleNode* root = Load(bytes, &doc);
  ASSERT_EQ(root->kind, PickleKind::kDict);
  const PickleNode* a = root->Get("a");
  ASSERT_NE(a, nullptr);
  ASSERT_EQ(a->items.size(), 4u);
  EXPECT_EQ(a->items[0]->int_value, 1);
  EXPECT_EQ(a->items[1]->int_value, -2);
  EXPECT_EQ(a->items[2]->int_value, 300);
  EXPECT_EQ(a->items[3]->int_value, 70000);
  const PickleNode* b = root->Get("b");
  ASSERT_EQ(b->kind, PickleKind::kTuple);
  EXPECT_TRUE(b->items[0]->bool_value);
  EXPECT_EQ(b->items[1]->kind, PickleKind::kNone);
  EXPECT_EQ(b->items[2]->float_value, 0.5);
  EXPECT_EQ(root->Get("c")->text, "h\xc3\xa9");
}

TEST(Pickle, LongAndMemo) {
  PickleDocument doc;
  // [2**40, -1, <10-byte long>, memo-shared list]
  const std::string bytes = P({0x80, 0x02, ']', 'q', 0, '(', 0x8a, 6, 0, 0, 0, 0, 0, 1, 0x8a, 1,
                               0xff, 0x8a, 10, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, ']', 'q', 1, 'h', 1,
                               'e', '.'});
  const PickleNode* root = Load(bytes, &doc);
  ASSERT_EQ(root->items.size(), 5u);
  EXPECT_EQ(root->items[0]->int_value, int64_t{1} << 40);
  EXPECT_EQ(root->items[1]->int_value, -1);
  EXPECT_EQ(root->items[2]->kind, PickleKind::kBigInt);
  EXPECT_EQ(root->items[2]->text.size(), 10u);
  EXPECT_EQ(root->items[3], root->items[4]);  // the same object through the memo
}

TEST(Pickle, GlobalsAreInertObjects) {
  PickleDocument doc;
  // os.system('echo owned') must not run: REDUCE on an unknown global builds an inert object.
  const std::string bytes = "\x80\x02" "cos\nsystem\nq\x00X\x0a\x00\x00\x00"
                            "echo owned\x85R."s;
  const PickleNode* root = Load(bytes, &doc);
  ASSERT_EQ(root->kind, PickleKind::kObject);
  EXPECT_EQ(root->QualifiedName(), "os.system");
  ASSERT_NE(root->args, nullptr);
  EXPECT_EQ(root->args->items[0]->text, "echo owned");
}

TEST(Pickle, NewObjAndBuildKeepState) {
  PickleDocument doc;
  // argparse.Namespace.__new__ + BUILD {'model': 'X()', 'size': 512}
  const std::string bytes = "\x80\x02" "cargparse\nNamespace\n)\x81}(X\x05\x00\x00\x00modelX\x03"
                            "\x00\x00\x00X()X\x04\x00\x00\x00sizeM\x00\x02ub."s;
  const PickleNode* root = Load(bytes, &doc);
  ASSERT_EQ(root->kind, PickleKind::kObject);
  EXPECT_EQ(root->QualifiedName(), "argparse.Namespace");
  ASSERT_NE(root->state, nullptr);
  EXPECT_EQ(root->state->Get("model")->text, "X()");
  EXPECT_EQ(root->state->Get("size")->int_value, 512);
}

TEST(Pickle, OrderedDictAndProtocol4Frames) {
  PickleDocument doc;
  // Protocol 4: FRAME, SHORT_BINUNICODE, STACK_GLOBAL, MEMOIZE.
  const std::string bytes = P({0x80, 0x04, 0x95, 12, 0, 0, 0, 0, 0, 0, 0, 0x8c, 11, 'c', 'o',
                               'l', 'l', 'e', 'c', 't', 'i', 'o', 'n', 's', 0x94, 0x8c, 11, 'O',
                               'r', 'd', 'e', 'r', 'e', 'd', 'D', 'i', 'c', 't', 0x94, 0x93, 0x94,
                               ')', 'R', 0x94, 0x8c, 1, 'k', 'K', 5, 's', '.'});
  const PickleNode* root = Load(bytes, &doc);
  ASSERT_EQ(root->kind, PickleKind::kDict);
  EXPECT_EQ(root->Get("k")->int_value, 5);
}

TEST(Pickle, MalformedInputIsAnError) {
  const auto fails = [](const std::string& bytes) {
    PickleDocument doc;
    EXPECT_THROW(Unpickle(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), "bad",
                          &doc),
                 Error)
        << "accepted " << bytes.size() << " bytes";
  };
  fails("");                                     // empty
  fails(P({0x80, 0x02, ']'}));                   // no STOP
  fails(P({0x80, 0x02, '.'}));                   // STOP on empty stack
  fails(P({0x80, 0x02, 'h', 7, '.'}));           // memo entry never stored
  fails(P({0x80, 0x02, 'X', 0xff, 0xff, 0, 0}));  // string longer than the data
  fails(P({0x80, 0x02, 'a', '.'}));              // APPEND on empty stack
  fails(P({0x80, 0x02, 'K', 1, 'a', '.'}));      // APPEND to a non-list
  fails(P({0x80, 0x02, 'u', '.'}));              // SETITEMS without MARK
  fails(P({0x80, 0x09, 'N', '.'}));              // unknown protocol
  fails(P({0x80, 0x02, 0x82, 1, '.'}));          // EXT1 is not supported
  fails(P({0x80, 0x02, 0x8b, 0xff, 0xff, 0xff, 0xff, '.'}));  // LONG4 negative length
  fails(P({0x80, 0x02, 'Q', '.'}));              // persistent id without a loader
  fails(P({0x80, 0x02, 0xff}));                  // invalid opcode
}

TEST(Pickle, LimitsAreEnforced) {
  PickleOptions options;
  options.max_memo_entries = 2;
  const std::string bytes = P({0x80, 0x02, 'N', 'q', 0, 'q', 1, 'q', 2, '.'});
  PickleDocument doc;
  EXPECT_THROW(Unpickle(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), "x", &doc,
                        nullptr, options),
               Error);
  options = PickleOptions();
  options.max_stack_size = 3;
  const std::string deep = P({0x80, 0x02, 'N', 'N', 'N', 'N', '.'});
  PickleDocument doc2;
  EXPECT_THROW(Unpickle(reinterpret_cast<const uint8_t*>(deep.data()), deep.size(), "x", &doc2,
                        nullptr, options),
               Error);
}

}  // namespace
}  // namespace scal3r
