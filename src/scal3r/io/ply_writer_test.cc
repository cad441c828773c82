#include "scal3r/io/ply_writer.h"

#include <gtest/gtest.h>

#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

std::vector<ColoredPoint> Cloud(bool sources) {
  std::vector<ColoredPoint> cloud;
  for (int i = 0; i < 7; ++i) {
    ColoredPoint p;
    p.position = Eigen::Vector3f(0.5f * i, -1.25f * i, 3.0f + i);
    p.r = static_cast<uint8_t>(10 * i);
    p.g = 200;
    p.b = static_cast<uint8_t>(255 - i);
    if (sources) {
      p.frame = i % 3 == 0 ? -1 : i;  // some points of unknown origin
      p.u = 12.5f + i;
      p.v = 0.25f * i;
    }
    cloud.push_back(p);
  }
  return cloud;
}

void ExpectEqual(const std::vector<ColoredPoint>& a, const std::vector<ColoredPoint>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].position, b[i].position);
    EXPECT_EQ(a[i].r, b[i].r);
    EXPECT_EQ(a[i].g, b[i].g);
    EXPECT_EQ(a[i].b, b[i].b);
    EXPECT_EQ(a[i].frame, b[i].frame);
    EXPECT_EQ(a[i].u, b[i].u);
    EXPECT_EQ(a[i].v, b[i].v);
  }
}

TEST(Ply, PlainCloudsKeepTheStandardLayout) {
  const auto path = testing::MakeTempDir("ply_plain") / "points.ply";
  WritePly(path, Cloud(false));
  const std::string data = ReadFileToString(path);
  EXPECT_EQ(data.find("property int frame"), std::string::npos);
  EXPECT_EQ(data.size() - (data.find("end_header\n") + 11), 7u * 15);
  ExpectEqual(ReadPly(path), Cloud(false));
}

TEST(Ply, SourcesRoundTripAsThreeMoreProperties) {
  const auto path = testing::MakeTempDir("ply_sources") / "points.ply";
  WritePly(path, Cloud(true));
  const std::string data = ReadFileToString(path);
  EXPECT_NE(data.find("property uchar blue\nproperty int frame\nproperty float u\nproperty float v\nend_header\n"),
            std::string::npos);
  EXPECT_EQ(data.size() - (data.find("end_header\n") + 11), 7u * 27);
  ExpectEqual(ReadPly(path), Cloud(true));
}

TEST(Ply, OtherLayoutsAndTruncationAreNamed) {
  const auto dir = testing::MakeTempDir("ply_bad");
  WritePly(dir / "a.ply", Cloud(true));
  std::string data = ReadFileToString(dir / "a.ply");
  WriteFileAtomically(dir / "short.ply", data.substr(0, data.size() - 5));
  try {
    ReadPly(dir / "short.ply");
    FAIL() << "a truncated file";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("short.ply: 184 bytes of vertex data for 7 vertices"), std::string::npos)
        << e.what();
  }
  // Counts the fuzzer found: not a number (std::stoll would throw its own exception), and one
  // whose bytes would overflow.
  for (const std::string count : {"seven", "99999999999999999999", "1537228672809129302"}) {
    std::string bad = data;
    bad.replace(bad.find("element vertex 7"), 16, "element vertex " + count);
    WriteFileAtomically(dir / "count.ply", bad);
    EXPECT_THROW(ReadPly(dir / "count.ply"), Error) << count;
  }
  const size_t at = data.find("property int frame");
  data.replace(at, 18, "property int index");
  WriteFileAtomically(dir / "other.ply", data);
  EXPECT_THROW(ReadPly(dir / "other.ply"), Error);
}

}  // namespace
}  // namespace scal3r
