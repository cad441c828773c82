#include "scal3r/io/association.h"

#include <gtest/gtest.h>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

Trajectory WithStamps(const std::vector<double>& stamps) {
  Trajectory t;
  for (size_t i = 0; i < stamps.size(); ++i) {
    t.timestamps_s.push_back(stamps[i]);
    Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
    pose(0, 3) = static_cast<double>(i);  // remembers the source index
    t.world_from_cam.push_back(pose);
  }
  return t;
}

TEST(Association, MatchesNearestWithinWindow) {
  const Trajectory reference = WithStamps({0.0, 0.1, 0.2, 0.3, 0.4, 0.5});
  const Trajectory estimate = WithStamps({0.098, 0.25, 0.405});
  const AssociationResult r = AssociateTrajectories(reference, estimate, AssociationOptions());
  // 0.25 is 0.05 away from both neighbours: no match. 0.098 -> 0.1, 0.405 -> 0.4.
  ASSERT_EQ(r.estimate_indices, (std::vector<size_t>{0, 2}));
  EXPECT_EQ(r.reference_indices, (std::vector<size_t>{1, 4}));
  EXPECT_EQ(r.max_possible, 3u);
  EXPECT_EQ(r.reference.position(1).x(), 4.0);
  EXPECT_EQ(r.estimate.position(1).x(), 2.0);
}

TEST(Association, ShorterReferenceDrivesTheMatching) {
  const Trajectory reference = WithStamps({0.1, 0.3});
  const Trajectory estimate = WithStamps({0.0, 0.1, 0.2, 0.3, 0.4});
  const AssociationResult r = AssociateTrajectories(reference, estimate, AssociationOptions());
  EXPECT_EQ(r.reference_indices, (std::vector<size_t>{0, 1}));
  EXPECT_EQ(r.estimate_indices, (std::vector<size_t>{1, 3}));
  EXPECT_EQ(r.max_possible, 2u);
}

TEST(Association, LongerSideMayRepeatAndTiesTakeFirst) {
  const Trajectory reference = WithStamps({1.0, 2.0, 3.0});
  const Trajectory estimate = WithStamps({1.001, 1.002});  // both nearest to 1.0
  const AssociationResult r = AssociateTrajectories(reference, estimate, AssociationOptions());
  EXPECT_EQ(r.reference_indices, (std::vector<size_t>{0, 0}));

  // Equidistant neighbours: the earlier one wins, as numpy's argmin.
  AssociationOptions wide;
  wide.max_diff_s = 0.6;
  const AssociationResult tie =
      AssociateTrajectories(WithStamps({1.0, 2.0, 3.0}), WithStamps({1.5, 2.5}), wide);
  EXPECT_EQ(tie.reference_indices, (std::vector<size_t>{0, 1}));
}

TEST(Association, UnsortedStampsUseLinearScan) {
  const Trajectory reference = WithStamps({0.3, 0.1, 0.2, 0.0});
  const Trajectory estimate = WithStamps({0.101, 0.299});
  const AssociationResult r = AssociateTrajectories(reference, estimate, AssociationOptions());
  EXPECT_EQ(r.reference_indices, (std::vector<size_t>{1, 0}));
}

TEST(Association, OffsetShiftsTheEstimate) {
  const Trajectory reference = WithStamps({10.0, 11.0, 12.0});
  const Trajectory estimate = WithStamps({0.0, 1.0});
  AssociationOptions options;
  options.offset_s = 10.0;
  const AssociationResult r = AssociateTrajectories(reference, estimate, options);
  EXPECT_EQ(r.reference_indices, (std::vector<size_t>{0, 1}));
  EXPECT_EQ(r.estimate.timestamps_s[1], 11.0);
}

TEST(Association, ErrorsAreReported) {
  EXPECT_THROW(AssociateTrajectories(WithStamps({0.0}), WithStamps({5.0}), AssociationOptions()),
               Error);
  Trajectory no_stamps = WithStamps({0.0});
  no_stamps.timestamps_s.clear();
  EXPECT_THROW(AssociateTrajectories(no_stamps, WithStamps({0.0}), AssociationOptions()), Error);
  AssociationOptions bad;
  bad.max_diff_s = -1.0;
  EXPECT_THROW(AssociateTrajectories(WithStamps({0.0}), WithStamps({0.0}), bad), Error);
}

}  // namespace
}  // namespace scal3r
