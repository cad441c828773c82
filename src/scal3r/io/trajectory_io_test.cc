#include "scal3r/io/trajectory_io.h"

#include <fstream>
#include <random>

#include <gtest/gtest.h>

#include "scal3r/geometry/rigid3.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

class TrajectoryIoTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::MakeTempDir("trajectory_io"); }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::filesystem::path Write(const std::string& name, const std::string& content) {
    const auto path = dir_ / name;
    std::ofstream(path) << content;
    return path;
  }

  // Expects reading `content` in `format` to throw an Error whose message contains `needle`.
  void ExpectError(TrajectoryFormat format, const std::string& content, const std::string& needle) {
    const auto path = Write("bad.txt", content);
    try {
      ReadTrajectory(path, format);
      ADD_FAILURE() << "no error for:\n" << content;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
          << "message '" << e.what() << "' lacks '" << needle << "'";
    }
  }

  std::filesystem::path dir_;
};

Trajectory RandomTrajectory(std::mt19937& rng, size_t n) {
  Trajectory trajectory;
  for (size_t i = 0; i < n; ++i) {
    trajectory.timestamps_s.push_back(1311868164.363181 + 0.0333 * static_cast<double>(i));
    trajectory.world_from_cam.push_back(Rigid3d::Random(rng, 10.0).ToMatrix());
  }
  return trajectory;
}

TEST_F(TrajectoryIoTest, TumRoundTripIsExact) {
  std::mt19937 rng(1);
  const Trajectory trajectory = RandomTrajectory(rng, 20);
  const auto path = dir_ / "traj.tum";
  WriteTumTrajectory(path, trajectory);
  const Trajectory read = ReadTumTrajectory(path);
  ASSERT_EQ(read.size(), trajectory.size());
  for (size_t i = 0; i < read.size(); ++i) {
    EXPECT_EQ(read.timestamps_s[i], trajectory.timestamps_s[i]);  // full precision
    EXPECT_EQ(read.position(i), trajectory.position(i));
    EXPECT_LT((read.world_from_cam[i] - trajectory.world_from_cam[i]).cwiseAbs().maxCoeff(), 1e-15);
  }
  // Timestamps and positions are written bit-exactly: a second round trip keeps them.
  const auto again = dir_ / "again.tum";
  WriteTumTrajectory(again, read);
  const Trajectory read_again = ReadTumTrajectory(again);
  EXPECT_EQ(read_again.timestamps_s, read.timestamps_s);
  for (size_t i = 0; i < read.size(); ++i) EXPECT_EQ(read_again.position(i), read.position(i));
}

TEST_F(TrajectoryIoTest, KittiRoundTripIsExact) {
  std::mt19937 rng(2);
  Trajectory trajectory = RandomTrajectory(rng, 20);
  trajectory.timestamps_s.clear();
  const auto path = dir_ / "traj.kitti";
  WriteKittiTrajectory(path, trajectory);
  const Trajectory read = ReadKittiTrajectory(path);
  ASSERT_EQ(read.size(), trajectory.size());
  EXPECT_FALSE(read.has_timestamps());
  for (size_t i = 0; i < read.size(); ++i) EXPECT_EQ(read.world_from_cam[i], trajectory.world_from_cam[i]);
}

TEST_F(TrajectoryIoTest, TumReadsQuaternionAsXyzwAndSkipsComments) {
  const auto path = Write("a.tum",
                          "# timestamp tx ty tz qx qy qz qw\n"
                          "\n"
                          "1.5 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n"
                          "   # indented comment\n"
                          "2.5\t4 5 6 0 0 0 2\r\n");
  const Trajectory t = ReadTumTrajectory(path);
  ASSERT_EQ(t.size(), 2u);
  EXPECT_EQ(t.timestamps_s[0], 1.5);
  EXPECT_EQ(t.position(0), Eigen::Vector3d(1, 2, 3));
  // qz = qw: 90 degrees about z, x axis maps to y.
  EXPECT_NEAR(t.world_from_cam[0](1, 0), 1.0, 1e-15);
  // The quaternion is normalised: (0, 0, 0, 2) is the identity.
  EXPECT_LT((t.world_from_cam[1].topLeftCorner<3, 3>() - Eigen::Matrix3d::Identity()).norm(), 1e-15);
}

TEST_F(TrajectoryIoTest, KittiKeepsRotationBlockAsRead) {
  const auto path = Write("a.kitti", "1 0 0 1 0 0.999999940 0 2 0 0 1 3\n");
  const Trajectory t = ReadKittiTrajectory(path);
  ASSERT_EQ(t.size(), 1u);
  EXPECT_EQ(t.world_from_cam[0](1, 1), 0.999999940);
  EXPECT_EQ(t.position(0), Eigen::Vector3d(1, 2, 3));
}

TEST_F(TrajectoryIoTest, EurocReadsNanosecondsAndWxyz) {
  const auto path = Write("data.csv",
                          "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], "
                          "q_RS_x [], q_RS_y [], q_RS_z [], v_x, v_y, v_z\n"
                          "1403636579758555392,4.688,-1.786,0.783,0.7071067811865476,0,0,"
                          "0.7071067811865476,0.1,0.2,0.3\n"
                          "1403636579763555584, 4.5, -1.5, 0.5, 1, 0, 0, 0\n");
  const Trajectory t = ReadEurocTrajectory(path);
  ASSERT_EQ(t.size(), 2u);
  EXPECT_EQ(t.timestamps_s[0], 1403636579758555392.0 / 1e9);
  EXPECT_EQ(t.position(0), Eigen::Vector3d(4.688, -1.786, 0.783));
  EXPECT_NEAR(t.world_from_cam[0](1, 0), 1.0, 1e-15);  // w first: 90 degrees about z
}

TEST_F(TrajectoryIoTest, EurocAcceptsHeaderWithoutHash) {
  const auto path = Write("data.csv", "timestamp,px,py,pz,qw,qx,qy,qz\n1000000000,1,2,3,1,0,0,0\n");
  const Trajectory t = ReadEurocTrajectory(path);
  ASSERT_EQ(t.size(), 1u);
  EXPECT_EQ(t.timestamps_s[0], 1.0);
}

TEST_F(TrajectoryIoTest, MalformedLinesNameFileAndLine) {
  ExpectError(TrajectoryFormat::kKitti, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n",
              "bad.txt:2: expected 12 numbers, got 11");
  ExpectError(TrajectoryFormat::kKitti, "1 0 0 0 0 1 0 0 0 0 1 0 5\n", "bad.txt:1:");
  ExpectError(TrajectoryFormat::kKitti, "# c\n1 0 0 0 0 1 0 x 0 0 1 0\n",
              "bad.txt:2: field 8 'x' is not a finite number");
  ExpectError(TrajectoryFormat::kTum, "1 0 0 0 0 0 0 1\n2 0 0 nan 0 0 0 1\n", "bad.txt:2:");
  ExpectError(TrajectoryFormat::kTum, "1 0 0 0 0 0 0 0\n", "bad.txt:1: quaternion is zero");
  ExpectError(TrajectoryFormat::kTum, "1 0 0 0 0 0 1\n", "bad.txt:1: expected 8 numbers");
  ExpectError(TrajectoryFormat::kTum, "# only a comment\n\n", "no poses");
  ExpectError(TrajectoryFormat::kEuroc, "#h\n1,2,3,4,1,0,0\n", "bad.txt:2: expected at least 8");
  ExpectError(TrajectoryFormat::kEuroc, "#h\n1,2,3,4,1,0,0,\n", "bad.txt:2: field 8");
}

TEST_F(TrajectoryIoTest, MissingFileIsAnError) {
  EXPECT_THROW(ReadTumTrajectory(dir_ / "missing.txt"), Error);
}

TEST_F(TrajectoryIoTest, FormatNames) {
  EXPECT_EQ(TrajectoryFormatFromString("kitti"), TrajectoryFormat::kKitti);
  EXPECT_EQ(TrajectoryFormatFromString("tum"), TrajectoryFormat::kTum);
  EXPECT_EQ(TrajectoryFormatFromString("euroc"), TrajectoryFormat::kEuroc);
  EXPECT_THROW(TrajectoryFormatFromString("csv"), Error);
}

TEST(FormatDouble, ShortestRoundTrip) {
  EXPECT_EQ(FormatDouble(0.1), "0.1");
  EXPECT_EQ(FormatDouble(1311868164.363181), "1311868164.363181");
  const double x = 0.1 + 0.2;
  EXPECT_EQ(std::stod(FormatDouble(x)), x);
}

}  // namespace
}  // namespace scal3r
