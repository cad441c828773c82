#include "scal3r/util/file_util.h"

#include <gtest/gtest.h>

#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

TEST(FileUtil, WriteAtomicallyReplacesContent) {
  const auto dir = testing::MakeTempDir("file_util");
  const auto path = dir / "out.txt";
  WriteFileAtomically(path, "first");
  EXPECT_EQ(ReadFileToString(path), "first");
  WriteFileAtomically(path, "second");
  EXPECT_EQ(ReadFileToString(path), "second");
  // Only the target file is left behind.
  int count = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    (void)entry;
    ++count;
  }
  EXPECT_EQ(count, 1);
  std::filesystem::remove_all(dir);
}

TEST(FileUtil, WriteIntoMissingFolderThrowsAndNamesPath) {
  const auto path = std::filesystem::path("/nonexistent_scal3r_dir/out.json");
  try {
    WriteFileAtomically(path, "x");
    FAIL() << "no exception";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent_scal3r_dir/out.json"), std::string::npos);
  }
}

TEST(FileUtil, ReadMissingFileThrows) {
  EXPECT_THROW(ReadFileToString("/nonexistent_scal3r_file"), Error);
}

}  // namespace
}  // namespace scal3r
