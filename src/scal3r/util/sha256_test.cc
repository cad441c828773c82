#include "scal3r/util/sha256.h"

#include <string>

#include <gtest/gtest.h>

namespace scal3r {
namespace {

TEST(Sha256, KnownVectors) {
  EXPECT_EQ(Sha256Hex("", 0), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc", 3), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  const std::string two_blocks = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
  EXPECT_EQ(Sha256Hex(two_blocks.data(), two_blocks.size()),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
}

TEST(Sha256, IncrementalEqualsOneShot) {
  std::string data;
  for (int i = 0; i < 1000; ++i) data.push_back(static_cast<char>(i * 7));
  Sha256 sha;
  for (size_t k = 0; k < data.size(); k += 37) sha.Update(data.data() + k, std::min<size_t>(37, data.size() - k));
  EXPECT_EQ(sha.HexDigest(), Sha256Hex(data.data(), data.size()));
}

}  // namespace
}  // namespace scal3r
